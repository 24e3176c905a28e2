//! The command line's reference page (docs/cli.md), from the parser.

use super::*;

/// Every subcommand and flag as Markdown, from the parser itself (docs/cli.md is this text;
/// tests/docs.rs checks it).
pub fn markdown_reference() -> String {
    use clap::CommandFactory;
    let mut cmd = Cli::command();
    cmd.build();
    let mut out = String::from(
        "# bdpm's command line\n\nEvery subcommand and every flag, as `bdpm help` gives them \
         (this file is generated from the parser and checked by `tests/docs.rs`; regenerate \
         with `BDPM_BLESS=1 cargo test --release --test docs`). `suggest` and `converge` \
         take `render`'s scene and count options and refuse, by name, the ones only a render \
         uses.\n",
    );
    let text = |s: Option<&clap::builder::StyledStr>| {
        s.map(|x| x.to_string().replace('\n', " "))
            .unwrap_or_default()
    };
    for sub in cmd.get_subcommands() {
        if sub.get_name() == "help" {
            continue;
        }
        out += &format!("\n## `bdpm {}`\n\n", sub.get_name());
        let about = text(sub.get_long_about().or(sub.get_about()));
        if !about.is_empty() {
            out += &format!("{about}\n\n");
        }
        out += "| argument | default | meaning |\n|---|---|---|\n";
        for a in sub.get_arguments() {
            let id = a.get_id().as_str();
            if id == "help" || id == "version" {
                continue;
            }
            let name = match (a.get_long(), a.get_short()) {
                (Some(l), Some(s)) => format!("`--{l}`, `-{s}`"),
                (Some(l), None) => format!("`--{l}`"),
                (None, Some(s)) => format!("`-{s}`"),
                (None, None) => format!("`{}`", id.to_uppercase()),
            };
            let takes_value = a.get_num_args().is_some_and(|n| n.takes_values());
            let name = if takes_value && a.get_long().is_some() {
                let v = a
                    .get_value_names()
                    .and_then(|v| v.first())
                    .map_or(id.to_uppercase(), |v| v.to_string());
                format!("{name} {v}")
            } else {
                name
            };
            let default: Vec<String> = if takes_value {
                a.get_default_values()
                    .iter()
                    .map(|v| v.to_string_lossy().to_string())
                    .collect()
            } else {
                Vec::new()
            };
            let mut help = text(a.get_long_help().or(a.get_help()));
            let values: Vec<String> = a
                .get_possible_values()
                .iter()
                .filter(|v| !v.is_hide_set())
                .map(|v| format!("`{}`", v.get_name()))
                .collect();
            if !values.is_empty() && takes_value {
                let sep = if help.is_empty() || help.ends_with('.') {
                    ""
                } else {
                    "."
                };
                help += &format!("{sep} One of {}.", values.join(", "));
                help = help.trim_start().to_string();
            }
            out += &format!(
                "| {name} | {} | {} |\n",
                if default.is_empty() {
                    String::new()
                } else {
                    format!("`{}`", default.join(","))
                },
                help.replace('|', "\\|")
            );
        }
    }
    out
}
