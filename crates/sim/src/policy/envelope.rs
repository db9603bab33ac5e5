//! Where a Cassie layout's recorded actions still mean something, so `validate` can flag unit or
//! offset errors in data it did not record.
use std::path::Path;

use crate::policy::control::ControlSpec;
use crate::sim::CassieSim;
use crate::sim::cassie::{ACTION_OFFSET, NU};
use crate::sim::observe::Layout;
use cassette_data::error::Result;

/// The PD-target envelope: beyond `joint range ± peak torque / kp` the motor saturates at every
/// reachable joint position, so such a target is a unit or scaling error (apex targets do
/// overshoot the joint range itself, by design of its stiff PD loop).
pub fn pd_target_envelope(joint_ranges: &[[f64; 2]; NU], peak_torque: &[f64; NU], kp: &[f64; NU]) -> [[f64; 2]; NU] {
    std::array::from_fn(|i| {
        let slack = peak_torque[i] / kp[i];
        [joint_ranges[i][0] - slack, joint_ranges[i][1] + slack]
    })
}

/// The envelope in the dataset's action units (PD targets relative to the motor offsets), one
/// `[low, high]` per action, from the model in `assets` and the layout's PD gains.
pub fn action_envelope(layout: Layout, assets: &Path) -> Result<Vec<[f64; 2]>> {
    let sim = CassieSim::load(&assets.join(crate::assets::MODEL_DIR))?;
    let kp = ControlSpec::for_layout(layout).kp;
    let targets = pd_target_envelope(&sim.motor_ranges(), &sim.motor_torque_limits(), &kp);
    Ok(targets.iter().zip(ACTION_OFFSET).map(|([lo, hi], offset)| [lo - offset, hi - offset]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn envelope_is_the_joint_range_widened_by_torque_over_kp() {
        let e = pd_target_envelope(&[[-1.0, 1.0]; NU], &[100.0; NU], &[50.0; NU]);
        assert_eq!(e[0], [-3.0, 3.0]);
    }

    #[test]
    fn actions_are_bounded_relative_to_the_motor_offsets() {
        let assets = crate::assets::test_dir();
        let e = action_envelope(Layout::Apex49, &assets).unwrap();
        let sim = CassieSim::load(&assets.join(crate::assets::MODEL_DIR)).unwrap();
        let targets = pd_target_envelope(
            &sim.motor_ranges(),
            &sim.motor_torque_limits(),
            &ControlSpec::for_layout(Layout::Apex49).kp,
        );
        assert_eq!(e.len(), NU);
        for j in 0..NU {
            assert_eq!(e[j], [targets[j][0] - ACTION_OFFSET[j], targets[j][1] - ACTION_OFFSET[j]]);
            assert!(e[j][0] < 0.0 && e[j][1] > 0.0, "a zero action is the motor offset, inside: {:?}", e[j]);
        }
    }
}
