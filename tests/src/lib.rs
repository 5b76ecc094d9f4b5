//! Cross-crate and host tests live in `tests/tests/`; this library holds what they and core's
//! unit tests share.

use std::fmt::Display;

/// True under CI (`CI=true`), where a test must not pass by skipping.
pub fn is_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

/// The one check for a test whose shared data or external tool is missing: under CI it fails
/// (panics with `why`), elsewhere it prints why the test is skipped and returns, so the caller
/// returns too.
pub fn skip_unless_ci(why: impl Display) {
    if is_ci() {
        panic!("{why} (required when CI=true)");
    }
    eprintln!("skipping: {why}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skipping_panics_exactly_under_ci() {
        let skipped = std::panic::catch_unwind(|| skip_unless_ci("data missing"));
        assert_eq!(skipped.is_err(), is_ci());
    }
}
