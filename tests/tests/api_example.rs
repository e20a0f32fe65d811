//! The example script of `docs/api.md`, run as a user would run it: the ```python block is
//! extracted, written to a file and run with `python3` against the real `pneumarm serve` on a
//! free loopback port (the ideal plant, so the hold does not depend on the simulator's speed in
//! debug builds). The script ends by itself (its requests and waits have timeouts).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

use std::path::Path;
use std::process::Command;

/// The first ```python block under `## Example` of docs/api.md.
fn example_script() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/api.md");
    let text = std::fs::read_to_string(&path).unwrap();
    let example = &text[text
        .find("\n## Example\n")
        .expect("an `## Example` section")..];
    let start = example.find("```python\n").expect("a ```python block") + "```python\n".len();
    let len = example[start..].find("\n```").expect("the block's end");
    example[start..start + len].to_owned()
}

#[test]
fn the_example_script_of_api_md_runs_against_the_server() {
    let script = example_script();
    let file = Path::new(env!("CARGO_TARGET_TMPDIR")).join("api_example.py");
    std::fs::write(&file, &script).unwrap();
    let (server, addr) = pneumarm_tests::serve(&["--plant", "ideal"]);
    let out = Command::new("python3")
        .arg(&file)
        .arg(format!("http://{addr}"))
        .output()
        .expect("python3 runs");
    drop(server);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "exit {}\n{stdout}\n{stderr}",
        out.status
    );
    let lines: Vec<&str> = stdout.lines().collect();
    let starts = [
        "server ",
        "ik 200 [",
        "lease 200 example",
        "goal 202 planned ",
        "holding ",
        "far goal 422 unreachable closest [",
        "estop estop",
        "goal while latched 409 latched",
        "reset holding",
        "released None",
    ];
    assert_eq!(lines.len(), starts.len(), "{stdout}");
    for (line, start) in lines.iter().zip(starts) {
        assert!(
            line.starts_with(start),
            "`{line}` should start with `{start}`\n{stdout}"
        );
    }
}
