//! # hoi — the hoiprior command line
//!
//! Episode sources (`inspect`, `convert`, `synth`; EgoDex `.hdf5`, HOT3D clip folders, flattened
//! GRAB `.npz`, our `.mcap`), the stages one at a time (`transitions`, `lift`, `align`, `export`,
//! `ik`), jobs (`run`, `retry`, `plan`, `status`, `gc`), `qa`, the generators (`train`,
//! `validate`, `sample`), `eval` and `demo`. Each command parses its arguments ([`args`]), calls
//! one library function and prints the result through [`render::emit`] (text, or JSON with
//! `--json`). Progress bars go to stderr on a terminal and stay quiet when piped.

use anyhow::{Context, Result, bail};
use args::{Cli, Command, EvalWhat};
use clap::Parser;
use hoiprior_datasets::inspect;
use hoiprior_jobs::engine::Mode;
use hoiprior_jobs::{eval, job};
use render::emit;
use std::path::Path;

mod align_cmd;
mod args;
mod demo;
mod export_cmd;
mod gen_cmd;
mod ik_cmd;
mod inspect_cmd;
mod lift_cmd;
mod qa_cmd;
mod render;
mod run_cmd;
mod synth_cmd;
mod transitions_cmd;

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let level = match cli.verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| level.into()))
        .try_init();
    match run(cli.command) {
        Ok(code) => std::process::ExitCode::from(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(hoiprior_jobs::driver::EXIT_FATAL)
        }
    }
}

/// Run one command; its exit code (0, or what `run`, `retry` and `qa` report).
fn run(command: Command) -> Result<u8> {
    match command {
        Command::Run { args } => return run_cmd::run(&args, Mode::All),
        Command::Retry { args, .. } => return run_cmd::run(&args, Mode::FailedOnly),
        Command::Qa { args } => {
            let r = qa_cmd::qa(&args)?;
            emit(&r, args.json);
            return Ok(r.exit_code());
        }
        Command::Train { args } => emit(&gen_cmd::train(&args)?, args.json),
        Command::Validate { args } => emit(&gen_cmd::validate(&args)?, args.json),
        Command::Sample { args } => emit(&gen_cmd::sample(&args)?, args.json),
        Command::Plan { job, failed, json } => emit(&run_cmd::plan(&job, failed)?, json),
        Command::Status { run, job, store, json } => {
            emit(&job::status(&run_cmd::store_of(job.as_deref(), store.as_deref())?, run.as_deref())?, json)
        }
        Command::Gc { job, store, dry_run, json } => emit(&job::gc(&run_cmd::store_of(job.as_deref(), store.as_deref())?, dry_run)?, json),
        Command::Inspect { path, json } => emit(&inspect::inspect(&path)?, json),
        Command::Convert { path, out, force } => emit(&inspect_cmd::convert(&path, &out, force)?, false),
        Command::Demo { out, hot3d } => demo::demo(&out, &hot3d)?,
        Command::Reference { out, check } => reference(&out, check)?,
        Command::Synth { out, episodes, seed, frames_per_episode, fps, no_render, jitter_mm, size_range, size, format, mistake } => {
            let opts =
                synth_cmd::SynthOpts { episodes, seed, frames: frames_per_episode, fps, render: !no_render, jitter_m: jitter_mm / 1000.0 };
            let range = synth_cmd::parse_size_range(&size_range)?;
            emit(&synth_cmd::synth(&out, &opts, range, &size, &format, mistake.as_deref())?, false)
        }
        Command::Transitions { path, mode, json, plot } => {
            emit(&transitions_cmd::detect(&path, transitions_cmd::parse_mode(&mode)?, plot.as_deref())?, json)
        }
        Command::Lift { path, out, opts, frame, hand, json } => emit(&lift_cmd::lift(&path, &out, &opts.opts(frame, &hand)?)?, json),
        Command::Align { path, object, pose, frame, hand, model, config, out, json } => {
            let src = align_cmd::object_source(&object, pose.as_deref(), frame, &hand)?;
            emit(&align_cmd::align(&path, &src, &model, &align_cmd::config(config.as_deref())?, out.as_deref())?, json)
        }
        Command::Export { path, out, object, model, window, config, json } => {
            let settings = export_cmd::settings(config.as_deref(), &model, window)?;
            emit(&export_cmd::export(&path, &export_cmd::objects(&object)?, &settings, &out)?, json)
        }
        Command::Eval { what } => evaluate(what)?,
        Command::Ik { path, model, json } => emit(&ik_cmd::ik(&path, &model)?, json),
    }
    Ok(0)
}

/// `hoi eval WHAT`: score a stage against the ground truth of a `hoi synth` folder.
fn evaluate(what: EvalWhat) -> Result<()> {
    match what {
        EvalWhat::Transitions { dir, mode, tolerance, json } => {
            emit(&eval::transitions::eval(&dir, &transitions_cmd::parse_modes(&mode)?, tolerance)?, json)
        }
        EvalWhat::Lift { dir, opts, json } => emit(&eval::lift::eval(&dir, &lift_cmd::config(&opts.opts(None, "right")?)?)?, json),
        EvalWhat::Propagate { dir, config, json } => {
            emit(&eval::propagate::eval(&dir, &export_cmd::settings(config.as_deref(), "open", None)?)?, json)
        }
        EvalWhat::Align { dir, max_offset_mm, seed, pose_noise_rad, true_hand, config, json } => {
            let cfg = align_cmd::config(config.as_deref())?;
            emit(&eval::align::eval(&dir, &cfg, max_offset_mm / 1000.0, pose_noise_rad, seed, true_hand)?, json)
        }
    }
    Ok(())
}

/// `hoi reference [--check]`: write the generated references, or fail when they are stale.
fn reference(out: &Path, check: bool) -> Result<()> {
    use clap::CommandFactory as _;
    let stale = hoiprior_jobs::reference::write_or_check(out, &Cli::command(), check).with_context(|| out.display().to_string())?;
    if !stale.is_empty() {
        bail!("stale generated references (run `hoi reference`): {}", stale.join(", "));
    }
    Ok(())
}
