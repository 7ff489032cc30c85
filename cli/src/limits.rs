//! Resource limits of every command: text inputs read with a size cap, counts (threads, frame
//! rate, iterations) bounded to sane ranges, values checked against a physical range where
//! they enter, and the memory estimate each command makes before its heavy part. A run whose
//! estimate exceeds the memory the process may use (`MemAvailable`, its address-space limit,
//! its cgroup) is refused with the estimate in the message, unless the user insists with
//! `--allow-large`.

use anyhow::{Context, Result, bail, ensure};
use guiding::{Scene, TargetParticles};
use sph_core::Vec3;
use std::io::Read;
use std::ops::RangeInclusive;
use std::path::Path;

/// Largest configuration, obstacle or batch file read (1 MiB; real ones are a few hundred
/// bytes). `--config /dev/zero` stops here instead of reading until the kernel kills it.
pub const MAX_TEXT_FILE: u64 = 1 << 20;

/// Largest `run.json` read (16 MiB: a record per frame is ~400 bytes, so ~40 000 frames).
pub const MAX_MANIFEST_FILE: u64 = 16 << 20;

// The physical ranges have their home in the library whose concept they are; the CLI checks
// them again only to name its own flags in the message.
pub use guiding::{DETAIL_RANGE, FPS_RANGE, MAX_ITERATIONS_PER_FRAME, MAX_LENGTH, MAX_SETTLE_TIME};
pub use sfs::{ALBEDO_RANGE, AMBIENT_RANGE, MAX_DOWNSCALE, MAX_LOWPASS_PX};
pub use sph_core::VISCOSITY_FACTOR_RANGE;

/// Bytes per fluid particle of a guided run (state, neighbour lists, guiding workspace and
/// the target particles), measured from the resident size of runs at two sizes.
pub const BYTES_PER_PARTICLE: u64 = 1200;

/// Bytes per pixel of one frame's shape from shading (the sparse Cholesky factor of the
/// normal equations and its workspace, the frame and its preprocessed copies). Measured as the
/// peak resident size of `fluidrec targets` on one frame: 133 MB at 352×288, 456 MB at
/// 704×576, 1905 MB at 1408×1152 (1090 and 1220 B per added pixel); command in
/// ARCHITECTURE.md.
pub const SFS_BYTES_PER_PIXEL: u64 = 1250;

/// Resident size of the binary before any frame or particle (libraries, thread pools).
pub const BASE_BYTES: u64 = 100 << 20;

/// Bytes per boundary sample of an obstacle while its surface is sampled (the sample, its
/// neighbour-grid slot and the de-duplication flags).
pub const BYTES_PER_BOUNDARY_SAMPLE: u64 = 40;

/// Read a text file of at most `cap` bytes; a larger file (or an endless device such as
/// `/dev/zero`) is refused after reading `cap + 1` bytes.
pub fn read_text_capped(path: &Path, cap: u64) -> Result<String> {
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut bytes = Vec::new();
    file.take(cap + 1)
        .read_to_end(&mut bytes)
        .with_context(|| format!("cannot read {}", path.display()))?;
    ensure!(
        bytes.len() as u64 <= cap,
        "{} is larger than {} KiB: not a fluidrec text file",
        path.display(),
        cap / 1024
    );
    String::from_utf8(bytes).with_context(|| format!("{} is not UTF-8 text", path.display()))
}

/// The memory this process may still use, in bytes (Linux): the least of `MemAvailable`
/// (`/proc/meminfo`), the room left under its address-space limit (`ulimit -v`, `prlimit
/// --as`) and the room left in its cgroup (`memory.max`). `None` when none is known.
pub fn available_memory() -> Option<u64> {
    let read = |p: &str| read_text_capped(Path::new(p), 1 << 16).ok();
    let field = |text: &str, key: &str| -> Option<u64> {
        let line = text.lines().find(|l| l.starts_with(key))?;
        line[key.len()..].split_whitespace().next()?.parse().ok()
    };
    let mut limits = Vec::new();
    if let Some(m) = read("/proc/meminfo") {
        limits.extend(field(&m, "MemAvailable:").map(|kib| kib.saturating_mul(1024)));
    }
    if let (Some(l), Some(status)) = (read("/proc/self/limits"), read("/proc/self/status")) {
        // "Max address space  <soft> <hard> bytes"; the soft limit is what allocations hit.
        if let (Some(limit), Some(used_kib)) =
            (field(&l, "Max address space"), field(&status, "VmSize:"))
        {
            limits.push(limit.saturating_sub(used_kib.saturating_mul(1024)));
        }
    }
    if let (Some(max), Some(current)) = (
        read("/sys/fs/cgroup/memory.max"),
        read("/sys/fs/cgroup/memory.current"),
    ) && let (Ok(max), Ok(current)) = (max.trim().parse::<u64>(), current.trim().parse::<u64>())
    {
        limits.push(max.saturating_sub(current));
    }
    limits.into_iter().min()
}

/// The largest `--threads` accepted: 4 × the cores (at least 4). More threads than that only
/// cost start-up time and memory (`--threads 10000` spent 90 s starting threads).
pub fn max_threads() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (4 * cores).max(4)
}

/// Check a `--threads` value.
pub fn check_threads(threads: Option<usize>) -> Result<()> {
    if let Some(t) = threads {
        let max = max_threads();
        ensure!(
            (1..=max).contains(&t),
            "--threads {t} is outside 1..={max} (4 × the cores of this machine)"
        );
    }
    Ok(())
}

/// Check that `value` is finite and inside `range`, naming it as `name` in the message.
pub fn check_range(name: &str, value: f32, range: RangeInclusive<f32>) -> Result<()> {
    ensure!(
        value.is_finite() && range.contains(&value),
        "{name} = {value} is outside {}..={}",
        range.start(),
        range.end()
    );
    Ok(())
}

/// Check a length in metres: finite, > 0 and at most [`MAX_LENGTH`].
pub fn check_length(name: &str, value: f32) -> Result<()> {
    ensure!(
        value.is_finite() && value > 0.0 && value <= MAX_LENGTH,
        "{name} = {value} m must be > 0 and at most {MAX_LENGTH} m"
    );
    Ok(())
}

/// A memory estimate made before the heavy part of a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MemoryEstimate {
    /// Fluid particles at the largest.
    pub fluid_particles: u64,
    /// Boundary samples of the obstacles.
    pub boundary_samples: u64,
    /// Pixels of one frame's shape from shading (0 when the command runs none).
    pub sfs_pixels: u64,
    /// Bytes of frames held in memory for the whole run (the demo's rendered video).
    pub held_frame_bytes: u64,
}

impl MemoryEstimate {
    /// Peak resident bytes.
    pub fn bytes(&self) -> u64 {
        BASE_BYTES
            .saturating_add(self.fluid_particles.saturating_mul(BYTES_PER_PARTICLE))
            .saturating_add(
                self.boundary_samples
                    .saturating_mul(BYTES_PER_BOUNDARY_SAMPLE),
            )
            .saturating_add(self.sfs_pixels.saturating_mul(SFS_BYTES_PER_PIXEL))
            .saturating_add(self.held_frame_bytes)
    }

    /// The line shown to the user before the run.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if self.sfs_pixels > 0 {
            parts.push(format!(
                "shape from shading of {} px frames",
                count(self.sfs_pixels)
            ));
        }
        if self.fluid_particles > 0 {
            parts.push(format!("{} fluid particles", count(self.fluid_particles)));
        }
        if self.held_frame_bytes > 0 {
            parts.push(format!("{} of frames", bytes(self.held_frame_bytes)));
        }
        if self.boundary_samples > 0 {
            parts.push(format!(
                "{} obstacle boundary samples",
                count(self.boundary_samples)
            ));
        }
        format!(
            "memory estimate: about {} ({})",
            bytes(self.bytes()),
            parts.join(", ")
        )
    }

    /// Refuse when the estimate exceeds the memory available to the process, unless
    /// `allow_large`.
    pub fn check(&self, allow_large: bool) -> Result<()> {
        if allow_large {
            return Ok(());
        }
        if let Some(available) = available_memory() {
            ensure!(
                self.bytes() < available,
                "{}, but only {} are available: use a larger --spacing, a smaller domain or \
                 smaller frames, or pass --allow-large to try anyway",
                self.describe(),
                bytes(available)
            );
        }
        Ok(())
    }
}

/// Refuse shape-from-shading heights no water has
/// ([`sfs::HeightField::check_plausible`]), with the flags that fix it.
pub fn check_heights(heights: &sfs::HeightField, depth: f32) -> Result<()> {
    heights
        .check_plausible(depth)
        .map_err(|e| anyhow::anyhow!("{e}: check --light and --albedo (or let them be estimated)"))
}

/// Refuse the first of `positions` outside the box `lo..=hi` (a NaN is outside too); `what`
/// names the file. The box is the domain widened by a margin: a particle there is a damaged
/// or foreign file, and the neighbour grid or the mesher would span it.
pub fn check_inside(positions: &[Vec3], lo: [f32; 3], hi: [f32; 3], what: &str) -> Result<()> {
    if let Some((i, p)) = guiding::first_outside(positions, lo, hi) {
        bail!(
            "{what}: particle {i} at ({}, {}, {}) is far outside the domain ({:?} to {:?} m)",
            p.x,
            p.y,
            p.z,
            lo,
            hi
        );
    }
    Ok(())
}

/// Refuse target particles the guidance must not follow
/// ([`guiding::TargetParticles::check_in_scene`]); `what` names the file.
pub fn check_targets(targets: &TargetParticles, scene: &Scene, what: &str) -> Result<()> {
    targets
        .check_in_scene(scene)
        .with_context(|| what.to_string())
}

/// `n` for a message: rounded to k, M or G, and never an overflowed integer.
pub(crate) fn count(n: u64) -> String {
    match n {
        u64::MAX => "more than 10^19".into(),
        n if n >= 1_000_000_000 => format!("{:.1}G", n as f64 / 1e9),
        n if n >= 1_000_000 => format!("{:.1}M", n as f64 / 1e6),
        n if n >= 10_000 => format!("{:.1}k", n as f64 / 1e3),
        n => n.to_string(),
    }
}

fn bytes(b: u64) -> String {
    let g = b as f64 / (1u64 << 30) as f64;
    if b == u64::MAX {
        "more than 16 EiB".into()
    } else if g >= 1.0 {
        format!("{g:.1} GiB")
    } else {
        format!("{:.0} MiB", (b as f64 / (1u64 << 20) as f64).max(1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_reads_are_capped() {
        let err = read_text_capped(Path::new("/dev/zero"), 1024).unwrap_err();
        assert!(err.to_string().contains("larger than 1 KiB"), "{err}");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.toml");
        std::fs::write(&p, "fps = 30\n").unwrap();
        assert_eq!(read_text_capped(&p, 9).unwrap(), "fps = 30\n");
        assert!(read_text_capped(&p, 8).is_err());
    }

    #[test]
    fn estimates_refuse_what_exceeds_the_machine() {
        let small = MemoryEstimate {
            fluid_particles: 20_000,
            sfs_pixels: 176 * 144,
            ..Default::default()
        };
        assert!(small.check(false).is_ok(), "{small:?}");
        assert!(small.describe().contains("fluid particles"));
        // A single 4000×3000 frame: ~15 GB for shape from shading alone.
        let big = MemoryEstimate {
            sfs_pixels: 4000 * 3000,
            ..Default::default()
        };
        assert!(big.bytes() > 14 << 30, "{big:?}");
        let huge = MemoryEstimate {
            fluid_particles: u64::MAX,
            ..Default::default()
        };
        assert_eq!(huge.bytes(), u64::MAX);
        assert!(huge.check(false).is_err());
        assert!(huge.check(true).is_ok());
    }

    #[test]
    fn values_are_bounded() {
        assert!(check_threads(Some(10_000)).is_err());
        assert!(check_threads(Some(0)).is_err());
        assert!(check_threads(Some(1)).is_ok());
        assert!(check_range("--fps", 1e30, FPS_RANGE).is_err());
        assert!(check_range("--fps", f32::NAN, FPS_RANGE).is_err());
        assert!(check_range("--fps", 25.0, FPS_RANGE).is_ok());
        assert!(check_length("--depth", 1e9).is_err());
        assert!(check_length("--depth", 0.1).is_ok());
        let field = |data: Vec<f32>| sfs::HeightField {
            cols: data.len(),
            rows: 1,
            dx: 1.0 / data.len() as f32,
            data,
        };
        assert!(check_heights(&field(vec![0.1, 0.12]), 0.1).is_ok());
        assert!(check_heights(&field(vec![0.1, 1e30]), 0.1).is_err());
        assert!(check_heights(&field(vec![f32::NAN]), 0.1).is_err());
    }
}
