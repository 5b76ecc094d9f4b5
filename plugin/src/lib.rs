//! Skeleton Pianist plugin.
