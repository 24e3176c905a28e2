//! The scene-file browser of the side panel's Open... button.

use eframe::egui;
use std::path::PathBuf;

/// A small scene-file browser (folders and .toml files), so no system dialog is needed.
pub(super) fn browser(ctx: &egui::Context, dir: &mut Option<PathBuf>) -> Option<String> {
    let mut chosen = None;
    let mut open = dir.is_some();
    let d = dir.clone()?;
    egui::Window::new("Open a scene")
        .open(&mut open)
        .default_size([420.0, 360.0])
        .show(ctx, |ui| {
            ui.label(d.display().to_string());
            if let Some(parent) = d.parent() {
                if ui.button("Up (..)").clicked() {
                    *dir = Some(parent.to_path_buf());
                }
            }
            egui::ScrollArea::vertical()
                .max_height(300.0)
                .show(ui, |ui| {
                    let mut entries: Vec<PathBuf> = std::fs::read_dir(&d)
                        .map(|rd| rd.filter_map(|e| e.ok()).map(|e| e.path()).collect())
                        .unwrap_or_default();
                    entries.sort();
                    for p in entries {
                        let name = p
                            .file_name()
                            .map(|n| n.to_string_lossy().to_string())
                            .unwrap_or_default();
                        if name.starts_with('.') {
                            continue;
                        }
                        if p.is_dir() {
                            if ui
                                .selectable_label(false, format!("[folder] {name}/"))
                                .clicked()
                            {
                                *dir = Some(p.clone());
                            }
                        } else if p.extension().is_some_and(|x| x == "toml")
                            && name != "Cargo.toml"
                            && ui.selectable_label(false, &name).clicked()
                        {
                            chosen = Some(p.to_string_lossy().to_string());
                        }
                    }
                });
        });
    if !open || chosen.is_some() {
        *dir = None;
    }
    chosen
}
