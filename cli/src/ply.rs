//! Binary little-endian PLY particle files.
//!
//! Vertex properties: `x y z` (float), `vx vy vz` (float), then optional `density` (float),
//! then `id` (uint). Every value is 4 bytes, little endian.

use anyhow::{Context, Result};
use sph_core::Vec3;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Particle arrays to write; `densities` is optional (fluid files have it, targets do not).
pub struct PlyParticles<'a> {
    /// Positions.
    pub positions: &'a [Vec3],
    /// Velocities.
    pub velocities: &'a [Vec3],
    /// Densities, if any.
    pub densities: Option<&'a [f32]>,
    /// Stable ids.
    pub ids: &'a [u32],
}

/// Write `particles` to `path` as binary little-endian PLY.
pub fn write_ply(path: &Path, particles: &PlyParticles<'_>) -> Result<()> {
    let n = particles.positions.len();
    anyhow::ensure!(
        particles.velocities.len() == n
            && particles.ids.len() == n
            && particles.densities.is_none_or(|d| d.len() == n),
        "particle arrays of different lengths"
    );
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = BufWriter::new(file);
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by fluidrec {}\nelement vertex {n}\n\
         property float x\nproperty float y\nproperty float z\n\
         property float vx\nproperty float vy\nproperty float vz\n",
        env!("CARGO_PKG_VERSION")
    );
    if particles.densities.is_some() {
        header.push_str("property float density\n");
    }
    header.push_str("property uint id\nend_header\n");
    w.write_all(header.as_bytes())?;
    for i in 0..n {
        let (p, v) = (particles.positions[i], particles.velocities[i]);
        for c in [p.x, p.y, p.z, v.x, v.y, v.z] {
            w.write_all(&c.to_le_bytes())?;
        }
        if let Some(d) = particles.densities {
            w.write_all(&d[i].to_le_bytes())?;
        }
        w.write_all(&particles.ids[i].to_le_bytes())?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Particle arrays read from a PLY file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlyData {
    /// Positions.
    pub positions: Vec<Vec3>,
    /// Velocities.
    pub velocities: Vec<Vec3>,
    /// Densities, when the file has them.
    pub densities: Option<Vec<f32>>,
    /// Ids.
    pub ids: Vec<u32>,
}

/// Read back a file written by [`write_ply`].
pub fn read_ply(path: &Path) -> Result<PlyData> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let end = b"end_header\n";
    let split = bytes
        .windows(end.len())
        .position(|w| w == end)
        .with_context(|| format!("{}: not a PLY file (no end_header)", path.display()))?
        + end.len();
    let header = std::str::from_utf8(&bytes[..split])
        .with_context(|| format!("{}: header is not text", path.display()))?;
    anyhow::ensure!(
        header.contains("format binary_little_endian 1.0"),
        "{}: only binary little-endian PLY is supported",
        path.display()
    );
    let n: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .with_context(|| format!("{}: no vertex element", path.display()))?
        .trim()
        .parse()
        .with_context(|| format!("{}: bad vertex count", path.display()))?;
    let props: Vec<&str> = header
        .lines()
        .filter_map(|l| l.strip_prefix("property "))
        .filter_map(|l| l.split_whitespace().nth(1))
        .collect();
    let expected = ["x", "y", "z", "vx", "vy", "vz"];
    anyhow::ensure!(
        props.len() >= 7 && props[..6] == expected && props.last() == Some(&"id"),
        "{}: unexpected vertex properties {props:?}",
        path.display()
    );
    let has_density = props.len() == 8 && props[6] == "density";
    let stride = props.len() * 4;
    let body = &bytes[split..];
    anyhow::ensure!(
        body.len() >= n * stride,
        "{}: file is truncated ({} bytes of {})",
        path.display(),
        body.len(),
        n * stride
    );
    let f = |o: usize| f32::from_le_bytes(body[o..o + 4].try_into().expect("4 bytes"));
    let (mut pos, mut vel, mut den, mut ids) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::new(),
        Vec::with_capacity(n),
    );
    for i in 0..n {
        let o = i * stride;
        pos.push(Vec3::new(f(o), f(o + 4), f(o + 8)));
        vel.push(Vec3::new(f(o + 12), f(o + 16), f(o + 20)));
        if has_density {
            den.push(f(o + 24));
        }
        let io = o + stride - 4;
        ids.push(u32::from_le_bytes(
            body[io..io + 4].try_into().expect("4 bytes"),
        ));
    }
    Ok(PlyData {
        positions: pos,
        velocities: vel,
        densities: has_density.then_some(den),
        ids,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_and_without_density() {
        let dir = tempfile::tempdir().unwrap();
        let pos = vec![Vec3::new(1.0, 2.0, 3.0), Vec3::new(-1.0, 0.5, 0.25)];
        let vel = vec![Vec3::new(0.1, 0.2, 0.3), Vec3::zeros()];
        let ids = vec![7, 42];
        for den in [None, Some(vec![1000.0f32, 998.5])] {
            let path = dir.path().join("p.ply");
            let parts = PlyParticles {
                positions: &pos,
                velocities: &vel,
                densities: den.as_deref(),
                ids: &ids,
            };
            write_ply(&path, &parts).unwrap();
            let back = read_ply(&path).unwrap();
            assert_eq!(back.positions, pos);
            assert_eq!(back.velocities, vel);
            assert_eq!(back.densities, den);
            assert_eq!(back.ids, ids);
            let size = std::fs::metadata(&path).unwrap().len() as usize;
            let stride = if den.is_some() { 32 } else { 28 };
            assert!(size > 2 * stride && size < 2 * stride + 400);
        }
    }

    #[test]
    fn truncated_file_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.ply");
        let pos = vec![Vec3::zeros(); 3];
        write_ply(
            &path,
            &PlyParticles {
                positions: &pos,
                velocities: &pos,
                densities: None,
                ids: &[1, 2, 3],
            },
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
        let err = read_ply(&path).unwrap_err().to_string();
        assert!(err.contains("truncated"), "{err}");
    }
}
