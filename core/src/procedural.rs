//! Procedural performer (being written).
