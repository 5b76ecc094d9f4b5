//! The second-order spring-damper every target of the procedural performer is followed by
//! (and the drift a trained network gets back), integrated at a fixed step.

use std::f32::consts::TAU;

use crate::synthesis::procedural::FRAME_DT_S;

/// Integration substeps per frame, so stiff springs stay stable at 1/30 s.
const SUBSTEPS: usize = 4;

/// A 2-D point following a target like a mass on a damped spring.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Spring {
    /// Current position.
    pub(crate) pos: [f32; 2],
    /// Current velocity per second.
    vel: [f32; 2],
}

impl Spring {
    pub(crate) fn at(pos: [f32; 2]) -> Self {
        Spring { pos, vel: [0.0; 2] }
    }

    /// One frame toward `target` (semi-implicit Euler in [`SUBSTEPS`] substeps).
    pub(crate) fn step(&mut self, target: [f32; 2], freq_hz: f32, zeta: f32) {
        let w = TAU * freq_hz;
        let h = FRAME_DT_S / SUBSTEPS as f32;
        for _ in 0..SUBSTEPS {
            for ((pos, vel), goal) in self.pos.iter_mut().zip(self.vel.iter_mut()).zip(target) {
                let accel = w * w * (goal - *pos) - 2.0 * zeta * w * *vel;
                *vel += accel * h;
                *pos += *vel * h;
            }
        }
    }
}
