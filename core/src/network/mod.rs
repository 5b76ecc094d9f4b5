//! The network of the paper and the ways to evaluate it, and the one place that chooses which
//! evaluator runs a model, offline ([`offline_evaluator`]) and live ([`live_evaluator`]).
//!
//! | evaluator | module | used for | tested against |
//! |---|---|---|---|
//! | fast, BatchNorm folded, f32 | [`fast`] | offline and live generation of every model it supports (eval-mode BatchNorm) | burn to 1e-5 offline and streaming |
//! | Chainer's float32 order | [`chainer_order`] | offline `--compat-2019` and per-window BatchNorm, models without the metric branch | burn to 1e-5; the authors' published outputs (`tests/tests/chainer_reference.rs`) |
//! | burn | [`model`] | training; every model the others refuse (offline: a metric branch with `--compat-2019` or per-window BatchNorm; live: per-window BatchNorm) | the reference of the other two |
//!
//! Every evaluator but Chainer's order runs both heads ([`model::OutputSpace`]): the paper's
//! 2-D skeleton (16 values per frame) and the 3-D body (24); Chainer's order covers the
//! authors' 2-D network only, so a 3-D model with `--compat-2019` or per-window BatchNorm runs
//! on burn.
//!
//! Each evaluator refuses a model with its own error ([`fast::FastError`],
//! [`chainer_order::ChainerOrderError`]); reading burn's weights into plain buffers, which
//! both do, fails with [`weights::WeightError`]. Model files are [`file`](mod@file), the import of the
//! authors' Chainer weights [`chainer_import`], the mean of a run's last epochs [`average`].

use std::sync::{Arc, Mutex, PoisonError, Weak};

pub mod average;
pub mod chainer_import;
pub mod chainer_order;
pub mod fast;
pub mod file;
pub mod model;
pub mod weights;

use chainer_order::ChainerNet;
use fast::FastNet;
use file::PianistModel;

/// What runs a model offline, chosen by [`offline_evaluator`].
pub enum OfflineEvaluator {
    /// The fast path with the model's folded weights.
    Fast(FastNet),
    /// Chainer's float32 operation order.
    ChainerOrder(ChainerNet),
    /// burn, for models the others refuse.
    Burn,
}

/// The offline evaluator of a model: `compat_2019` and per-window BatchNorm run in Chainer's
/// order (burn when it refuses the model, e.g. for a metric branch), everything else on the
/// fast path (burn when it refuses the model).
pub fn offline_evaluator(model: &PianistModel, compat_2019: bool) -> OfflineEvaluator {
    if compat_2019 || model.net.batch_norm_per_window {
        return ChainerNet::from_model(model).map_or(OfflineEvaluator::Burn, |net| {
            OfflineEvaluator::ChainerOrder(net)
        });
    }
    FastNet::from_model(model).map_or(OfflineEvaluator::Burn, OfflineEvaluator::Fast)
}

/// What runs a model live, chosen by [`live_evaluator`].
pub enum LiveEvaluator {
    /// The fast path's streaming step, on weights shared by every engine of the model.
    Fast(Arc<FastNet>),
    /// burn, stepped one window at a time, for models the fast path refuses.
    Burn,
}

/// The live evaluator of a model: the fast path when it supports the model, else burn
/// (Chainer's order has no streaming step).
pub fn live_evaluator(model: &Arc<PianistModel>) -> LiveEvaluator {
    fast_net_for(model).map_or(LiveEvaluator::Burn, LiveEvaluator::Fast)
}

/// The fast-path weights of every model an engine was built for while the model lives, so
/// several engines (a mode change, a worker restart) share one extraction.
static FAST_NETS: Mutex<Vec<(Weak<PianistModel>, Arc<FastNet>)>> = Mutex::new(Vec::new());

/// The model's fast-path weights, extracted on first use and shared afterwards; `None` when
/// the fast path refuses the model (e.g. `batch_norm_per_window`), so burn runs it.
pub fn fast_net_for(model: &Arc<PianistModel>) -> Option<Arc<FastNet>> {
    let mut cache = FAST_NETS.lock().unwrap_or_else(PoisonError::into_inner);
    cache.retain(|(weak, _)| weak.strong_count() > 0);
    if let Some((_, net)) = cache
        .iter()
        .find(|(weak, _)| std::ptr::eq(weak.as_ptr(), Arc::as_ptr(model)))
    {
        return Some(net.clone());
    }
    let net = Arc::new(FastNet::from_model(model).ok()?);
    cache.push((Arc::downgrade(model), net.clone()));
    Some(net)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::model::{default_device, ModelConfig};

    fn model(config: ModelConfig, per_window: bool) -> PianistModel {
        let mut model = PianistModel::new(config, &default_device());
        model.net.batch_norm_per_window = per_window;
        model
    }

    #[test]
    fn offline_choice_follows_the_table() {
        let no_metric = ModelConfig {
            metric_branch: false,
            ..ModelConfig::default()
        };
        let choice = |config: ModelConfig, per_window, compat| match offline_evaluator(
            &model(config, per_window),
            compat,
        ) {
            OfflineEvaluator::Fast(_) => "fast",
            OfflineEvaluator::ChainerOrder(_) => "chainer",
            OfflineEvaluator::Burn => "burn",
        };
        assert_eq!(choice(ModelConfig::default(), false, false), "fast");
        assert_eq!(choice(ModelConfig::default(), false, true), "burn");
        assert_eq!(choice(ModelConfig::default(), true, false), "burn");
        assert_eq!(choice(no_metric.clone(), false, false), "fast");
        assert_eq!(choice(no_metric.clone(), false, true), "chainer");
        assert_eq!(choice(no_metric, true, false), "chainer");
    }

    #[test]
    fn live_choice_is_fast_unless_refused_and_shares_the_weights() {
        let a = Arc::new(model(ModelConfig::default(), false));
        let (LiveEvaluator::Fast(first), LiveEvaluator::Fast(second)) =
            (live_evaluator(&a), live_evaluator(&a))
        else {
            panic!("default models run on the fast path");
        };
        assert!(Arc::ptr_eq(&first, &second));
        let other = Arc::new(model(ModelConfig::default(), false));
        assert!(!Arc::ptr_eq(&first, &fast_net_for(&other).unwrap()));
        let per_window = Arc::new(model(ModelConfig::default(), true));
        assert!(matches!(live_evaluator(&per_window), LiveEvaluator::Burn));
    }
}
