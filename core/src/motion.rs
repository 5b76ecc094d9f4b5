//! Motion data formats (being written).
