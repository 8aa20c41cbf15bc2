//! A self-test of the libtorch install: which libtorch is loaded, which device tch will use,
//! and whether a tiny network actually learns. `ocirl doctor` prints it.

use std::path::{Path, PathBuf};

use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// The libtorch folder (`.../torch/lib`) this crate was linked against, as recorded by the
/// build script; empty when unknown.
pub const LINKED_LIBTORCH_LIB: &str = env!("OCIRL_LIBTORCH_LIB");

/// The libtorch version tch 0.27 is written for.
pub const EXPECTED_LIBTORCH_VERSION: &str = "2.15.0";

/// Errors of the libtorch self-test.
#[derive(Debug, thiserror::Error)]
pub enum TorchCheckError {
    /// The version of the loaded libtorch could not be determined.
    #[error("cannot tell the libtorch version: {0}")]
    UnknownVersion(String),
    /// Training the probe network did not lower its loss.
    #[error("the probe network did not learn: loss went from {first:.4} to {last:.4}")]
    DidNotLearn {
        /// Loss before the first update.
        first: f64,
        /// Loss after the last update.
        last: f64,
    },
    /// libtorch reported an error.
    #[error(transparent)]
    Torch(#[from] tch::TchError),
}

/// The folder of the `libtorch_cpu.so` mapped into this process, read from `/proc/self/maps`
/// (Linux), so the answer describes the library actually loaded, not the one we hoped for.
pub fn loaded_libtorch_lib() -> Option<PathBuf> {
    // Touch libtorch so it is certainly mapped.
    let _ = tch::utils::get_num_threads();
    let maps = std::fs::read_to_string("/proc/self/maps").ok()?;
    maps.lines()
        .filter_map(|line| line.split_whitespace().nth(5))
        .find(|path| path.ends_with("/libtorch_cpu.so"))
        .and_then(|path| Path::new(path).parent().map(Path::to_path_buf))
}

/// The version of the libtorch in `lib_dir` (`.../torch/lib`), read from the wheel's
/// `torch/version.py` (`__version__ = '2.15.0+cu130'` gives `2.15.0+cu130`).
pub fn libtorch_version(lib_dir: &Path) -> Result<String, TorchCheckError> {
    let version_py = lib_dir.join("../version.py");
    let text = std::fs::read_to_string(&version_py).map_err(|err| {
        TorchCheckError::UnknownVersion(format!("{}: {err}", version_py.display()))
    })?;
    text.lines()
        .find_map(|line| line.strip_prefix("__version__ = "))
        .map(|v| v.trim().trim_matches(|c| c == '\'' || c == '"').to_owned())
        .ok_or_else(|| {
            TorchCheckError::UnknownVersion(format!(
                "{}: no __version__ line",
                version_py.display()
            ))
        })
}

/// The device ocirl trains on: the first CUDA device when one is usable, else the CPU.
pub fn default_device() -> Device {
    Device::cuda_if_available()
}

/// Trains a 2-16-1 MLP on a fixed regression problem for `steps` Adam updates on `device` and
/// returns the loss before each update and after the last one (`steps + 1` values).
/// Errors when the final loss is not below the first, which would mean tch does not learn.
pub fn train_probe_mlp(device: Device, steps: usize) -> Result<Vec<f64>, TorchCheckError> {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(device);
    let root = vs.root();
    let net = nn::seq()
        .add(nn::linear(&root / "l1", 2, 16, Default::default()))
        .add_fn(|x| x.relu())
        .add(nn::linear(&root / "l2", 16, 1, Default::default()));
    let mut opt = nn::Adam::default().build(&vs, 1e-2)?;
    let xs = Tensor::linspace(-1.0, 1.0, 64, (Kind::Float, device)).view([32, 2]);
    let ys = (xs.select(1, 0) * 2.0 - xs.select(1, 1)).unsqueeze(1);
    let mut losses = Vec::with_capacity(steps + 1);
    for _ in 0..steps {
        let loss = net.forward(&xs).mse_loss(&ys, tch::Reduction::Mean);
        losses.push(loss.double_value(&[]));
        opt.backward_step(&loss);
    }
    let last = net
        .forward(&xs)
        .mse_loss(&ys, tch::Reduction::Mean)
        .double_value(&[]);
    losses.push(last);
    let first = losses[0];
    // Written so that a NaN loss also fails.
    if last.partial_cmp(&first) != Some(std::cmp::Ordering::Less) {
        return Err(TorchCheckError::DidNotLearn { first, last });
    }
    Ok(losses)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probe_mlp_learns_on_cpu() {
        let losses = train_probe_mlp(Device::Cpu, 50).unwrap();
        assert_eq!(losses.len(), 51);
        assert!(losses[50] < 0.5 * losses[0], "{losses:?}");
    }

    #[test]
    fn loaded_libtorch_is_the_expected_version() {
        let lib = loaded_libtorch_lib().expect("libtorch_cpu.so is mapped");
        let version = libtorch_version(&lib).unwrap();
        assert!(version.starts_with(EXPECTED_LIBTORCH_VERSION), "{version}");
    }

    #[test]
    fn version_file_errors_name_the_file() {
        let err = libtorch_version(Path::new("/nonexistent/torch/lib")).unwrap_err();
        assert!(err.to_string().contains("version.py"), "{err}");
    }
}
