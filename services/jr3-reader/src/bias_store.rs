//! The bias of this run's JR3 tare, kept in the run directory
//! (`<run_dir>/<service>.bias.toml`) so that a reader restarted mid-run
//! (after a crash, by the supervisor's policy) goes on with it instead of
//! taring again: the arm may be in contact then, and a tare under load would
//! hide that load from the controller and the operator.
//!
//! A new run has a new run directory, so it tares afresh as `jr3.toml` says.

use std::path::{Path, PathBuf};

use nalgebra::Vector6;
use serde::{Deserialize, Serialize};

/// The file's contents.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SavedBias {
    /// Tick of the sample that completed the tare.
    pub tick: u64,
    /// The bias in S: Fx, Fy, Fz (N), Mx, My, Mz (N·m).
    pub bias: [f64; 6],
}

/// Where the bias of service `name` lives in `run_dir`.
pub fn path(run_dir: &Path, name: &str) -> PathBuf {
    run_dir.join(format!("{name}.bias.toml"))
}

/// The bias an earlier reader of this run saved, if any.
pub fn load(path: &Path) -> anyhow::Result<Option<SavedBias>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(anyhow::anyhow!(
                "{}: cannot read the saved bias: {e}",
                path.display()
            ));
        }
    };
    let saved: SavedBias = toml::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e.message()))?;
    if !saved.bias.iter().all(|v| v.is_finite()) {
        return Err(anyhow::anyhow!(
            "{}: bias: expected six finite numbers, got {:?}",
            path.display(),
            saved.bias
        ));
    }
    Ok(Some(saved))
}

/// Writes `bias` (whole or not at all: a temporary file renamed over it).
pub fn save(path: &Path, tick: u64, bias: &Vector6<f64>) -> anyhow::Result<()> {
    let saved = SavedBias {
        tick,
        bias: [bias[0], bias[1], bias[2], bias[3], bias[4], bias[5]],
    };
    let text = toml::to_string(&saved)?;
    let tmp = path.with_extension("toml.tmp");
    // Created 0640: a bias another user could write would bend every wrench.
    reflex_runtime::access::create_run_file(&tmp)
        .and_then(|mut f| std::io::Write::write_all(&mut f, text.as_bytes()))
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| anyhow::anyhow!("{}: cannot save the bias: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_saved_bias_reads_back_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("reflex-bias-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = path(&dir, "jr3-reader");
        assert_eq!(load(&p).unwrap(), None);
        let bias = Vector6::new(0.1, -1.0 / 3.0, 2.5e-7, 7.0, -0.0, 1e300);
        save(&p, 199, &bias).unwrap();
        let back = load(&p).unwrap().unwrap();
        assert_eq!(back.tick, 199);
        for (a, b) in back.bias.iter().zip(bias.iter()) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        std::fs::write(&p, "tick = 1\nbias = [1.0, 2.0]\n").unwrap();
        assert!(
            load(&p)
                .unwrap_err()
                .to_string()
                .contains("jr3-reader.bias.toml")
        );
        std::fs::write(&p, "tick = 1\nbias = [1, 2, 3, 4, 5, 6]\nextra = 1\n").unwrap();
        assert!(load(&p).unwrap_err().to_string().contains("extra"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
