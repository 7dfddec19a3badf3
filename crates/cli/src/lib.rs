//! The library behind the `hapticell` command line: each subcommand in its
//! own module under [`cmd`], the real-time run they share ([`live`]), the
//! scenario format ([`scenario`]) and what `simulate` writes ([`output`]). The binary (`main.rs`) only parses the
//! arguments and dispatches; the Python package (`crates/python`) calls
//! the same functions, so a scenario run from Python writes the same files.

pub mod cmd;
pub mod devices;
pub mod haply;
pub mod live;
pub mod output;
pub mod scenario;

/// `text` on one line: line breaks as spaces, every other control
/// character escaped (`\u{1b}`): how an error and its causes are shown.
///
/// ```
/// assert_eq!(hapticell::one_line("a\nb\u{1b}[2J"), "a b\\u{1b}[2J");
/// ```
pub fn one_line(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '\n' | '\r' => out.push(' '),
            c if c.is_control() => out.extend(c.escape_default()),
            c => out.push(c),
        }
    }
    out
}
