//! Training: recordings and the synthetic corpus as data sets, and the trainer.

pub mod dataset;
pub mod train;
