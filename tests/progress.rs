//! What loading reports while it runs, and that it reports nothing once done, also for a
//! scene built without a file's load around it (the embedded scenes, the viewer's default):
//! a phase left set would keep the viewer's status bar saying "loading". One test in its own
//! process: the phase is global.

use bdpm::scene::progress;

#[test]
fn no_phase_outlives_a_load() {
    assert_eq!(progress::current(), None);
    for name in ["default", "paper_cornell"] {
        bdpm::scene::embedded_scene(name).unwrap();
        assert_eq!(progress::current(), None, "after embedded:{name}");
    }
    // A scene file with an OBJ (parsed, checked, a tree built), and a bare OBJ.
    let root = env!("CARGO_MANIFEST_DIR");
    for file in [
        "assets/caustics.toml",
        "assets/cornell_color.toml",
        "assets/caustics.obj",
    ] {
        let path = std::path::Path::new(root).join(file);
        bdpm::scene::load_scene(&path).unwrap();
        assert_eq!(progress::current(), None, "after {file}");
    }
    // A phase entered inside another is left for the outer one, not for idle.
    let outer = progress::enter(progress::Phase::Parsing);
    {
        let _inner = progress::enter(progress::Phase::Tree);
        assert!(progress::current().unwrap().contains("tree"));
    }
    assert_eq!(progress::current().as_deref(), Some("parsing the mesh"));
    drop(outer);
    assert_eq!(progress::current(), None);
}
