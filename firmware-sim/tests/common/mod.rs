//! Helpers shared by the integration tests.

/// A command's output that must have succeeded: its stdout and the JSON object on its last
/// line.
pub fn json_last(out: std::process::Output) -> (String, serde_json::Value) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let last = text.lines().last().unwrap_or_default();
    let v = serde_json::from_str(last).unwrap_or_else(|e| panic!("{e}: {text}"));
    (text, v)
}
