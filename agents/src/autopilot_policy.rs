//! The rule-based expert, [`Autopilot`], lives in the simulator (`ocirl_sim::autopilot`: it is
//! privileged ground truth, shared with the Python package, which carries no libtorch); here it
//! becomes a [`Policy`] that evaluation and collection drive like any learned one.

use ocirl_sim::autopilot::{Autopilot, AutopilotError};
use ocirl_sim::{Action, Env, Obs};

use crate::eval::{Policy, PolicyError};

impl From<AutopilotError> for PolicyError {
    fn from(e: AutopilotError) -> Self {
        match e {
            AutopilotError::Config(msg) => PolicyError::Config(msg),
            AutopilotError::NonFinite(msg) => PolicyError::Other(msg),
        }
    }
}

impl Policy for Autopilot {
    fn name(&self) -> String {
        "autopilot".into()
    }

    fn reset(&mut self, env: &Env) -> Result<(), PolicyError> {
        Autopilot::reset(self, env);
        Ok(())
    }

    /// The applied action (with noise, when configured).
    fn act(&mut self, _obs: &Obs, env: &Env) -> Result<Action, PolicyError> {
        Ok(self.checked_control(env)?.applied)
    }
}
