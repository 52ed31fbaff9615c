//! Stage `lift` under the stage contract.

use crate::{Config, Input, LiftError, NAME, Output, VERSION};
use hoiprior_core::stage::{Reporter, Scope, Stage};

/// Stage `lift`: the grasped object's mask, metric depth, mesh and world pose at each transition.
#[derive(Debug, Clone, Copy, Default)]
pub struct Lift;

impl Stage for Lift {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = VERSION;
    const SCOPE: Scope = Scope::Episode;
    type Config = Config;
    type Input<'a> = Input<'a>;
    type Output = Output;
    type Error = LiftError;

    fn run_key(config: &Config, input: &Input<'_>) -> String {
        crate::run_key(config, input)
    }

    fn run(config: &Config, input: &mut Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, LiftError> {
        crate::run(config, input, reporter)
    }
}
