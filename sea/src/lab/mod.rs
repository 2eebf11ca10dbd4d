//! The lab: measuring and tuning the controllers, in process or on the
//! stack: plant identification, Bode responses, parameter sweeps, the
//! baselines' tuning, the quality scorecard and the paper's experiments.

pub(crate) mod bode;
pub mod experiment;
pub(crate) mod identify;
pub(crate) mod identify_run;
pub(crate) mod quality;
pub(crate) mod sweep;
pub(crate) mod tune;
