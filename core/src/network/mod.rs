//! The network of the paper and the ways to evaluate it: the burn model (training and the
//! reference), model files, the import of the authors' Chainer weights, the fast folded path
//! and the path in Chainer's float32 operation order.

pub mod chainer_import;
pub mod chainer_order;
pub mod fast;
pub mod file;
pub mod model;
