//! # hoiprior-jobs
//!
//! The per-episode pipeline shared by the `hoi` command line, and (as they land) the job runner
//! and the Python package: [`pipeline::prior_episode`] runs transitions → align → propagate →
//! export on one episode and adds it to a prior dataset.
//!
//! * Inputs: an episode file (any supported source), where its objects come from (its own meshes
//!   and poses, or a `hoi lift` output folder), the hand model, stage configs.
//! * Outputs: the prior file and manifest row ([`hoiprior_export::dataset::add`]) and a summary.
//! * Does not: schedule many episodes (the job runner), or print (the binary does).

pub mod pipeline;
