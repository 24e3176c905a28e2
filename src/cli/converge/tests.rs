use super::*;

#[test]
fn every_label_of_the_chart_has_its_glyphs() {
    let labels = [
        "seconds",
        "rel MSE",
        "1e-3",
        "1e0",
        "1e12",
        "-.",
        "dashed bias2",
        "bdpm-r0.5",
    ];
    for text in METHODS.iter().map(|m| m.0).chain(labels) {
        for ch in text.chars().filter(|c| *c != ' ') {
            assert!(FONT.iter().any(|(f, _)| *f == ch), "{ch:?} of {text:?}");
        }
    }
    // A glyph draws inside its 6 x 7 cell and at least one pixel.
    let mut lit = Vec::new();
    text_at(&mut |x, y, _| lit.push((x, y)), "1e-2", 10, 20, 1, [0; 3]);
    assert!(!lit.is_empty());
    assert!(lit
        .iter()
        .all(|&(x, y)| (10..10 + 24).contains(&x) && (20..27).contains(&y)));
}
