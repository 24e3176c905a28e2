//! The image view: the texture of the current view mode, zoom and pan, the region drag,
//! the probe under the pointer and the colour bar.

use super::app::App;
use super::views::{self, ColourBar, ToneMap, ViewMode};
use super::worker::Command;
use eframe::egui::{self, Color32, Pos2, Rect, Sense, Vec2};

impl App {
    pub(super) fn image_view(&mut self, ui: &mut egui::Ui) {
        // Long: the image panel drawn top to bottom in egui's immediate mode (toolbar, image,
        // zoom and pan, probe, region drag): each part reads and writes the same view state,
        // and split apart they would pass it around piecemeal.
        ui.horizontal(|ui| {
            // Each label before its widget.
            let l = ui.label("view");
            egui::ComboBox::from_id_salt("view")
                .selected_text(self.mode.label())
                .height(500.0)
                .show_ui(ui, |ui| {
                    for m in ViewMode::ALL {
                        ui.selectable_value(
                            &mut self.mode,
                            m,
                            // The number is the key that selects the view; the views past
                            // 9 have none.
                            if m.key() <= 9 {
                                format!("{} {}", m.key(), m.label())
                            } else {
                                m.label().to_string()
                            },
                        );
                    }
                })
                .response
                .labelled_by(l.id);
            if self.mode == ViewMode::Image {
                let l = ui.label(format!("exposure {:+.1} EV", self.exposure));
                // Wide enough that a pixel of drag is a tenth of a stop, not a third.
                ui.spacing_mut().slider_width = 160.0;
                let r = ui
                    .add(
                        egui::Slider::new(&mut self.exposure, -8.0..=8.0)
                            .step_by(0.1)
                            .show_value(false),
                    )
                    .labelled_by(l.id)
                    .on_hover_text("Exposure in stops; double-click: back to 0 EV");
                // A slider senses drags only: its double-click needs the click sense added.
                if r.interact(egui::Sense::click()).double_clicked() {
                    self.exposure = 0.0;
                }
                if self.exposure != 0.0
                    && ui
                        .small_button("0 EV")
                        .on_hover_text("Reset the exposure")
                        .clicked()
                {
                    self.exposure = 0.0;
                }
                let l = ui.label("tone map");
                egui::ComboBox::from_id_salt("tone map")
                    .selected_text(format!("{:?}", self.tone))
                    .show_ui(ui, |ui| {
                        for t in [ToneMap::Filmic, ToneMap::Reinhard, ToneMap::Clamp] {
                            ui.selectable_value(&mut self.tone, t, format!("{t:?}"));
                        }
                    })
                    .response
                    .labelled_by(l.id);
            }
            if ui
                .button("Fit (F)")
                .on_hover_text("Fit the image to the view (F)")
                .clicked()
            {
                self.zoom = None;
                self.pan = Vec2::ZERO;
            }
            if ui
                .button("1:1")
                .on_hover_text("One image pixel per screen pixel (Shift+1)")
                .clicked()
            {
                self.zoom = Some(1.0);
            }
        });
        let Some(snap) = self.snapshot.clone() else {
            ui.centered_and_justified(|ui| ui.label("rendering the first iteration ..."));
            return;
        };
        self.update_texture(ui.ctx());
        self.update_texture_a(ui.ctx());
        let Some(tex) = &self.texture else { return };
        let avail = ui.available_rect_before_wrap();
        let bar_h = if self.bar.is_some() || self.mode == ViewMode::Components {
            44.0
        } else {
            0.0
        };
        // A strip above the image for the captions of A and B, when they are shown.
        let caption_h = if self.show_a || (self.side_by_side && self.texture_a.is_some()) {
            22.0
        } else {
            0.0
        };
        let full = Rect::from_min_max(
            avail.min + Vec2::new(0.0, caption_h),
            Pos2::new(avail.max.x, avail.max.y - bar_h),
        );
        // Side by side: A on the left, the live render B (and all interaction) on the right.
        let (area, area_a) = match (&self.texture_a, self.side_by_side) {
            (Some(_), true) => {
                let mid = full.center().x;
                (
                    Rect::from_min_max(Pos2::new(mid + 2.0, full.min.y), full.max),
                    Some(Rect::from_min_max(
                        full.min,
                        Pos2::new(mid - 2.0, full.max.y),
                    )),
                )
            }
            _ => (full, None),
        };
        let (w, h) = (snap.width as f32, snap.height as f32);
        let fit = (area.width() / w).min(area.height() / h).max(0.01);
        let zoom = self.zoom.unwrap_or(fit);
        let size = Vec2::new(w, h) * zoom;
        let rect = Rect::from_center_size(area.center() + self.pan, size);
        let resp = ui.allocate_rect(area, Sense::click_and_drag());
        let painter = ui.painter_at(area);
        painter.rect_filled(area, 0.0, Color32::from_gray(24));
        painter.image(
            tex.id(),
            rect,
            Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
            Color32::WHITE,
        );
        self.image_rect = Some(rect);
        let caption = |at: Rect, text: String| {
            ui.painter().text(
                at.min + Vec2::new(8.0, 3.0 - caption_h),
                egui::Align2::LEFT_TOP,
                text,
                egui::FontId::proportional(14.0),
                Color32::from_rgb(255, 230, 120),
            );
        };
        let a_name = snap.reference.as_ref().map(|a| a.name.clone());
        if let (Some(aa), Some(ta), Some(name)) = (area_a, &self.texture_a, &a_name) {
            let pa = ui.painter_at(aa);
            pa.rect_filled(aa, 0.0, Color32::from_gray(24));
            pa.image(
                ta.id(),
                Rect::from_center_size(aa.center() + self.pan, size),
                Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
                Color32::WHITE,
            );
            caption(aa, format!("A: {name}"));
            caption(area, format!("B: live render ({})", self.mode.label()));
        } else if let (true, Some(name)) = (self.showing_a(), &a_name) {
            caption(area, format!("A: {name} (A: back to the live render)"));
        } else if self.show_a && a_name.is_none() {
            caption(
                area,
                "no image A: load a reference or pin the render".into(),
            );
        }
        let to_px = |p: Pos2| ((p.x - rect.min.x) / zoom, (p.y - rect.min.y) / zoom);
        let to_screen = |x: f32, y: f32| Pos2::new(rect.min.x + x * zoom, rect.min.y + y * zoom);
        // Zoom with the wheel about the cursor; pan with the right or middle button.
        if resp.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                let f = (scroll * 0.002).exp();
                let new = (zoom * f).clamp(0.05, 64.0);
                if let Some(c) = resp.hover_pos() {
                    let rel = c - area.center() - self.pan;
                    self.pan += rel - rel * (new / zoom);
                }
                self.zoom = Some(new);
            }
        }
        // Pan with the right or middle button, from the button's events themselves: a press,
        // a fast move and a release can all arrive within one slow frame, where the state at
        // frame time shows no drag at all.
        let events = ui.input(|i| i.events.clone());
        let pan_button = |b: &egui::PointerButton| {
            matches!(
                b,
                egui::PointerButton::Middle | egui::PointerButton::Secondary
            )
        };
        for e in events {
            match e {
                egui::Event::PointerButton {
                    pos,
                    button,
                    pressed: true,
                    ..
                } if pan_button(&button) && area.contains(pos) => self.pan_from = Some(pos),
                egui::Event::PointerMoved(p) => {
                    if let Some(last) = self.pan_from {
                        self.pan += p - last;
                        self.pan_from = Some(p);
                    }
                }
                egui::Event::PointerButton {
                    pos,
                    button,
                    pressed: false,
                    ..
                } if pan_button(&button) => {
                    if let Some(last) = self.pan_from.take() {
                        self.pan += pos - last;
                    }
                }
                egui::Event::PointerGone => self.pan_from = None,
                _ => {}
            }
        }
        // Region: drag with the left button.
        if resp.drag_started_by(egui::PointerButton::Primary) {
            // Where the button went down, not where the drag was recognised (a few pixels on).
            self.drag_start = ui
                .ctx()
                .input(|i| i.pointer.press_origin())
                .or(resp.interact_pointer_pos());
        }
        if let (Some(a), Some(b)) = (self.drag_start, resp.interact_pointer_pos()) {
            if resp.dragged_by(egui::PointerButton::Primary) {
                self.region_drag = Some((a, b));
            }
        }
        if resp.drag_stopped() {
            if let Some((a, b)) = self.region_drag.take() {
                let (ax, ay) = to_px(a);
                let (bx, by) = to_px(b);
                let clampx = |v: f32| v.clamp(0.0, w) as u32;
                let clampy = |v: f32| v.clamp(0.0, h) as u32;
                let r = [
                    clampx(ax.min(bx)),
                    clampy(ay.min(by)),
                    clampx(ax.max(bx).ceil()),
                    clampy(ay.max(by).ceil()),
                ];
                if r[2] > r[0] && r[3] > r[1] {
                    self.push(Command::Region(r));
                }
            }
            self.drag_start = None;
        }
        if resp.double_clicked() {
            self.push(Command::Region([0, 0, snap.width, snap.height]));
        }
        // The region, like the paper's red rectangle.
        let reg = snap.region;
        let rr = Rect::from_min_max(
            to_screen(reg[0] as f32, reg[1] as f32),
            to_screen(reg[2] as f32, reg[3] as f32),
        );
        if reg != [0, 0, snap.width, snap.height] {
            painter.rect_stroke(
                rr,
                0.0,
                egui::Stroke::new(2.0, Color32::RED),
                egui::StrokeKind::Outside,
            );
        }
        if let Some((a, b)) = self.region_drag {
            painter.rect_stroke(
                Rect::from_two_pos(a, b),
                0.0,
                egui::Stroke::new(1.5, Color32::YELLOW),
                egui::StrokeKind::Outside,
            );
        }
        // Pixel probe.
        if let Some(p) = resp.hover_pos() {
            let (x, y) = to_px(p);
            if x >= 0.0 && y >= 0.0 && x < w && y < h && self.region_drag.is_none() {
                let i = (y as u32 * snap.width + x as u32) as usize;
                resp.on_hover_ui_at_pointer(|ui| probe(ui, &snap, x as u32, y as u32, i));
            }
        }
        // Colour bar / legend.
        let legend = Rect::from_min_max(Pos2::new(avail.min.x, avail.max.y - bar_h), avail.max);
        if self.mode == ViewMode::Components {
            let p = ui.painter_at(legend);
            let y = legend.min.y + 6.0;
            let mut x = legend.min.x + 8.0;
            for (c, t) in [
                (Color32::RED, "interaction"),
                (Color32::GREEN, "camera-path"),
                (Color32::from_rgb(60, 90, 255), "light-path"),
            ] {
                p.rect_filled(
                    Rect::from_min_size(Pos2::new(x, y), Vec2::new(14.0, 14.0)),
                    2.0,
                    c,
                );
                p.text(
                    Pos2::new(x + 18.0, y),
                    egui::Align2::LEFT_TOP,
                    t,
                    egui::FontId::proportional(13.0),
                    Color32::LIGHT_GRAY,
                );
                x += 120.0;
            }
            p.text(
                Pos2::new(x + 10.0, y),
                egui::Align2::LEFT_TOP,
                format!(
                    "full intensity = relative sigma {:.3} (one iteration); dark grey: no signal",
                    self.component_scale
                ),
                egui::FontId::proportional(13.0),
                Color32::LIGHT_GRAY,
            );
        } else if let Some(bar) = self.bar {
            colour_bar(ui, legend, &bar);
        }
    }
}

fn colour_bar(ui: &mut egui::Ui, r: Rect, bar: &ColourBar) {
    let p = ui.painter_at(r);
    let strip = Rect::from_min_max(
        Pos2::new(r.min.x + 60.0, r.min.y + 6.0),
        Pos2::new(r.max.x - 60.0, r.min.y + 20.0),
    );
    let n = 64;
    for k in 0..n {
        let t = (k as f32 + 0.5) / n as f32;
        let c = if bar.diverging {
            views::diverging(t)
        } else {
            views::sequential(t)
        };
        let x0 = strip.min.x + strip.width() * k as f32 / n as f32;
        let x1 = strip.min.x + strip.width() * (k + 1) as f32 / n as f32;
        p.rect_filled(
            Rect::from_min_max(Pos2::new(x0, strip.min.y), Pos2::new(x1 + 1.0, strip.max.y)),
            0.0,
            Color32::from_rgb(c[0], c[1], c[2]),
        );
    }
    let font = egui::FontId::proportional(12.0);
    let (lo, hi) = if bar.log2 {
        (1.0 / bar.hi, bar.hi)
    } else {
        (bar.lo, bar.hi)
    };
    p.text(
        Pos2::new(strip.min.x - 4.0, strip.center().y),
        egui::Align2::RIGHT_CENTER,
        format!("{lo:.3}"),
        font.clone(),
        Color32::LIGHT_GRAY,
    );
    p.text(
        Pos2::new(strip.max.x + 4.0, strip.center().y),
        egui::Align2::LEFT_CENTER,
        format!("{hi:.3}"),
        font.clone(),
        Color32::LIGHT_GRAY,
    );
    p.text(
        Pos2::new(strip.center().x, strip.max.y + 2.0),
        egui::Align2::CENTER_TOP,
        bar.unit,
        font,
        Color32::LIGHT_GRAY,
    );
}

/// The pixel probe: what the hovered pixel holds.
fn probe(ui: &mut egui::Ui, s: &super::worker::Snapshot, x: u32, y: u32, i: usize) {
    let c = s.image[i];
    let n = &s.noise.get(i);
    ui.label(format!("pixel ({x}, {y})"));
    ui.label(format!("RGB {:.4} {:.4} {:.4}", c[0], c[1], c[2]));
    ui.label(format!("L {:.5}   NB {}", n.l, s.nb[i]));
    let root =
        |v: Option<f64>| v.map_or("n/a".to_string(), |x| format!("{:.4}", x.max(0.0).sqrt()));
    if let Some(t) = n.terms {
        ui.label(format!(
            "terms: interaction {}  camera {}  light {}",
            root(Some(t[0])),
            root(Some(t[1])),
            root(Some(t[2]))
        ));
    } else {
        ui.label("terms: not estimable yet");
    }
    ui.label(format!(
        "sigma predicted {}  measured {}",
        root(n.var_predicted),
        root(n.var_measured)
    ));
}
