//! The one output path of `hoi`: every command's result is printed as text or, with `--json`,
//! as pretty-printed JSON.

/// A command's result: serializes as its `--json` output and prints itself as text.
pub trait Render: serde::Serialize {
    /// Print the human-readable form to stdout.
    fn text(&self);
}

/// Print `r` as pretty JSON (`json`) or as text.
pub fn emit<T: Render + ?Sized>(r: &T, json: bool) {
    if json {
        println!("{}", serde_json::to_string_pretty(r).expect("report serializes"));
    } else {
        r.text();
    }
}
