//! Config tests as data: every file in configs/bad carries, on its first line, the
//! error `mss check` must give for it (`# error: <text>`); every config in configs/
//! must pass `mss check`.

use std::path::Path;
use std::process::Command;

fn configs_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}

fn check(path: &Path) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mss"))
        .arg("check")
        .arg(path)
        .output()
        .expect("run mss check");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

#[test]
fn bad_configs_give_their_errors() {
    let mut n = 0;
    for entry in std::fs::read_dir(configs_dir().join("bad")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let expected = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# error: "))
            .unwrap_or_else(|| {
                panic!(
                    "{}: first line must be `# error: <expected text>`",
                    path.display()
                )
            });
        let (ok, stderr) = check(&path);
        assert!(!ok, "{} was accepted", path.display());
        assert!(
            stderr.contains(expected),
            "{}: expected an error containing\n  {expected}\ngot\n  {stderr}",
            path.display()
        );
        // Every error names the file.
        assert!(
            stderr.contains(path.file_name().unwrap().to_str().unwrap()),
            "{stderr}"
        );
        n += 1;
    }
    assert!(n >= 10, "only {n} bad configs");
}

#[test]
fn shipped_configs_are_valid() {
    let mut n = 0;
    for entry in std::fs::read_dir(configs_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let (ok, stderr) = check(&path);
            assert!(ok, "{}: {stderr}", path.display());
            n += 1;
        }
    }
    assert!(n >= 3);
}

/// The other parameter set and the paper's stress scale are one key away in each of the
/// paper's condition configs (condition II's per-particle policy has a stand-in fitted to
/// each set).
#[test]
fn the_paper_set_and_scale_are_one_key_away() {
    for name in ["condition-i.toml", "condition-ii.toml"] {
        for set in [r#"model.preset="paper""#, r#"model.stress-scale="paper""#] {
            let out = Command::new(env!("CARGO_BIN_EXE_mss"))
                .arg("check")
                .arg(configs_dir().join(name))
                .args(["--set", set])
                .output()
                .expect("run mss check");
            assert!(
                out.status.success(),
                "{name} --set {set}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
}
