//! Cross-crate and host tests live in `tests/tests/`.
