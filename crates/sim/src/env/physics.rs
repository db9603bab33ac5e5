//! One MuJoCo model and its data, as every environment but Cassie needs it: load a model file or a
//! generated MJCF string, reset, set the state, step with a control, read qpos and qvel.
//! (The Cassie simulator in sim/ keeps its own wrapper, with PD loops, pushes and sensors.)
use cassette_data::error::{Error, Result};
use mujoco_rs::prelude::*;
use std::path::{Path, PathBuf};

/// Keeps MuJoCo's warnings on stderr only: by default MuJoCo also appends them to MUJOCO_LOG.TXT
/// in the working directory (gymnasium's half_cheetah.xml warns on every load, for its deprecated
/// `settotalmass`).
///
/// # Safety
/// Call it at the start of the program, before any thread uses MuJoCo.
pub unsafe fn log_mujoco_to_stderr_only() {
    // SAFETY: the caller guarantees that no other thread uses MuJoCo yet.
    unsafe {
        mujoco_rs::wrappers::mj_logging::set_log_config(
            mujoco_rs::wrappers::mj_logging::log_config().with_logto_file(false),
        )
    };
}

pub struct Physics {
    data: MjData<Box<MjModel>>,
    /// The model file, or a label such as "maze2d-umaze (generated MJCF)", for error messages.
    source: PathBuf,
}

impl Physics {
    /// Compiles a model file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let model = MjModel::from_xml(path).map_err(|e| Error::invalid(path, "model", e.to_string()))?;
        Ok(Self::with_model(model, path.to_path_buf()))
    }

    /// Compiles MJCF text that cassette generated; `label` names it in errors.
    pub fn from_mjcf(xml: &str, label: &str) -> Result<Self> {
        let source = PathBuf::from(format!("{label} (generated MJCF)"));
        let model = MjModel::from_xml_string(xml).map_err(|e| Error::invalid(&source, "model", e.to_string()))?;
        Ok(Self::with_model(model, source))
    }

    fn with_model(model: MjModel, source: PathBuf) -> Self {
        Physics { data: MjData::new(Box::new(model)), source }
    }

    pub fn source(&self) -> &Path {
        &self.source
    }

    pub fn nq(&self) -> usize {
        self.data.model().ffi().nq as usize
    }

    pub fn nv(&self) -> usize {
        self.data.model().ffi().nv as usize
    }

    pub fn nu(&self) -> usize {
        self.data.model().ffi().nu as usize
    }

    /// Physics timestep (s).
    pub fn timestep(&self) -> f64 {
        self.data.model().ffi().opt.timestep
    }

    /// The model's default pose (gymnasium's `init_qpos`).
    pub fn qpos0(&self) -> &[f64] {
        self.data.model().qpos0()
    }

    /// Control range of each actuator; unlimited actuators get ±inf.
    pub fn ctrl_range(&self) -> Vec<[f64; 2]> {
        let m = self.data.model();
        let limited = m.actuator_ctrllimited();
        m.actuator_ctrlrange()
            .iter()
            .zip(limited)
            .map(|(r, &on)| if on { *r } else { [f64::NEG_INFINITY, f64::INFINITY] })
            .collect()
    }

    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// Simulated time (s) since the last reset.
    pub fn time(&self) -> f64 {
        self.data.ffi().time
    }

    /// mj_resetData: time 0, the default pose, zero velocity, control and warm start.
    pub fn reset(&mut self) {
        self.data.reset();
    }

    /// Sets qpos and qvel and runs mj_forward (what gymnasium's and mujoco_py's `set_state` do).
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<()> {
        for (field, got, want) in [("qpos", qpos.len(), self.nq()), ("qvel", qvel.len(), self.nv())] {
            if got != want {
                return Err(Error::invalid(&self.source, field, format!("{got} values, the model has {want}")));
            }
        }
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        Ok(())
    }

    /// Writes the control (`ctrl.len()` must be nu; MuJoCo clamps it to ctrlrange) and runs
    /// `frames` mj_steps.
    pub fn step(&mut self, ctrl: &[f64], frames: usize) {
        self.data.ctrl_mut().copy_from_slice(ctrl);
        for _ in 0..frames {
            self.data.step();
        }
    }

    /// NaN/inf in the state, or MuJoCo's own instability warnings since the last reset.
    pub fn diverged(&self) -> bool {
        let w = &self.data.ffi().warning;
        let warned = [MjtWarning::mjWARN_BADQACC, MjtWarning::mjWARN_BADQPOS, MjtWarning::mjWARN_BADQVEL]
            .iter()
            .any(|&k| w[k as usize].number > 0);
        warned || !self.qpos().iter().chain(self.qvel()).all(|x| x.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SLIDER: &str = r#"<mujoco><option timestep="0.01" gravity="0 0 0"/>
        <worldbody><body><joint name="x" type="slide" axis="1 0 0" damping="1"/>
        <geom type="sphere" size="0.1" mass="1"/></body></worldbody>
        <actuator><motor joint="x" gear="1" ctrlrange="-2 2"/></actuator></mujoco>"#;

    #[test]
    fn steps_a_generated_model_and_checks_state_lengths() {
        let mut p = Physics::from_mjcf(SLIDER, "slider").unwrap();
        assert_eq!((p.nq(), p.nv(), p.nu()), (1, 1, 1));
        assert_eq!(p.ctrl_range(), vec![[-2.0, 2.0]]);
        // A control beyond the range is clamped by MuJoCo: 5 acts as 2.
        p.step(&[5.0], 1);
        let v_clamped = p.qvel()[0];
        p.reset();
        p.step(&[2.0], 1);
        assert_eq!(p.qvel()[0], v_clamped);
        assert!(v_clamped > 0.0 && !p.diverged());
        let err = p.set_state(&[0.0, 1.0], &[0.0]).unwrap_err().to_string();
        assert!(err.contains("slider (generated MJCF): qpos: 2 values, the model has 1"), "{err}");
        p.set_state(&[f64::NAN], &[0.0]).unwrap();
        assert!(p.diverged());
    }

    #[test]
    fn a_broken_model_names_its_source() {
        let err = Physics::from_mjcf("<mujoco><worldbody><geom type=\"nonsense\"/></worldbody></mujoco>", "bad")
            .err()
            .unwrap();
        assert!(err.to_string().starts_with("bad (generated MJCF): model:"), "{err}");
        let err = Physics::from_file(Path::new("/nonexistent/model.xml")).err().unwrap();
        assert!(err.to_string().starts_with("/nonexistent/model.xml: model:"), "{err}");
    }
}
