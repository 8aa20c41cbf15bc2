//! `ocirl doctor`: proves the installation works end to end, or says what is wrong.

use anyhow::{Context, bail};
use ocirl_agents::torch_check;
use serde::Serialize;

use crate::cli::DoctorArgs;

/// What `ocirl doctor` found.
#[derive(Debug, Serialize)]
struct Report {
    ocirl_version: &'static str,
    rustc: &'static str,
    libtorch_version: String,
    libtorch_lib: String,
    device: String,
    cuda_devices: i64,
    threads: i32,
    probe_steps: u32,
    probe_loss_first: f64,
    probe_loss_last: f64,
    /// `ocirl_sim::harness::bench::trajectory_fingerprint` of 2,000 steps: equal on two machines =
    /// their simulators step bit-identically.
    sim_fingerprint: String,
    /// The probe network's final loss, bit for bit (hex): equal on two machines = their
    /// libtorch trains this probe bit-identically.
    torch_fingerprint: String,
}

/// Env steps of the simulator's fingerprint (about 0.1 s).
const FINGERPRINT_STEPS: u64 = 2_000;

/// Runs `ocirl doctor`.
pub fn run(args: &DoctorArgs) -> anyhow::Result<()> {
    let lib = torch_check::loaded_libtorch_lib()
        .or_else(|| {
            (!torch_check::LINKED_LIBTORCH_LIB.is_empty())
                .then(|| torch_check::LINKED_LIBTORCH_LIB.into())
        })
        .context("cannot find the loaded libtorch; run tools/setup.sh")?;
    let version = torch_check::libtorch_version(&lib)?;
    if version.split('+').next() != Some(torch_check::EXPECTED_LIBTORCH_VERSION) {
        bail!(
            "libtorch {version} is loaded from {}, but ocirl needs {}: run tools/setup.sh --force",
            lib.display(),
            torch_check::EXPECTED_LIBTORCH_VERSION
        );
    }
    let device = torch_check::default_device();
    let losses = torch_check::train_probe_mlp(device, args.steps as usize)
        .context("the probe network failed to train")?;
    let report = Report {
        ocirl_version: env!("CARGO_PKG_VERSION"),
        rustc: env!("OCIRL_RUSTC_VERSION"),
        libtorch_version: version,
        libtorch_lib: lib.display().to_string(),
        device: format!("{device:?}"),
        cuda_devices: tch::Cuda::device_count(),
        threads: tch::utils::get_num_threads(),
        probe_steps: args.steps,
        probe_loss_first: losses[0],
        probe_loss_last: *losses.last().expect("at least one loss"),
        sim_fingerprint: ocirl_sim::harness::bench::trajectory_fingerprint(FINGERPRINT_STEPS)
            .context("the simulator's fingerprint run failed")?,
        torch_fingerprint: format!(
            "{:016x}",
            losses.last().expect("at least one loss").to_bits()
        ),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("ocirl      {}", report.ocirl_version);
        println!("toolchain  {}", report.rustc);
        println!(
            "libtorch   {} ({})",
            report.libtorch_version, report.libtorch_lib
        );
        println!(
            "device     {} ({} CUDA devices visible)",
            report.device, report.cuda_devices
        );
        println!("threads    {}", report.threads);
        println!(
            "probe MLP  loss {:.4} -> {:.4} in {} Adam steps: tch links and learns",
            report.probe_loss_first, report.probe_loss_last, report.probe_steps
        );
        println!(
            "determinism  simulator {}, libtorch probe {} (equal on two machines = bit-identical results)",
            report.sim_fingerprint, report.torch_fingerprint
        );
        println!("all good");
    }
    Ok(())
}
