//! Binary little-endian PLY particle files.
//!
//! Vertex properties: `x y z` (float), `vx vy vz` (float), then optional `density` (float),
//! then `id` (uint), then optional `layer` (uint: the target layer λ of eq. 4, 0 = surface).
//! Every value is 4 bytes, little endian. The reader finds properties by name.

use anyhow::{Context, Result};
use guiding::TargetParticles;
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
    /// Target layers, if any.
    pub layers: Option<&'a [u16]>,
}

/// Write `particles` to `path` as binary little-endian PLY.
pub fn write_ply(path: &Path, particles: &PlyParticles<'_>) -> Result<()> {
    let n = particles.positions.len();
    anyhow::ensure!(
        particles.velocities.len() == n
            && particles.ids.len() == n
            && particles.densities.is_none_or(|d| d.len() == n)
            && particles.layers.is_none_or(|l| l.len() == n),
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
    header.push_str("property uint id\n");
    if particles.layers.is_some() {
        header.push_str("property uint layer\n");
    }
    header.push_str("end_header\n");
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
        if let Some(l) = particles.layers {
            w.write_all(&u32::from(l[i]).to_le_bytes())?;
        }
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
    /// Target layers, when the file has them.
    pub layers: Option<Vec<u16>>,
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
    let index = |name: &str| props.iter().position(|p| *p == name);
    let required = ["x", "y", "z", "vx", "vy", "vz", "id"];
    let missing: Vec<&str> = required
        .iter()
        .copied()
        .filter(|r| index(r).is_none())
        .collect();
    anyhow::ensure!(
        missing.is_empty(),
        "{}: vertex properties {missing:?} are missing (has {props:?})",
        path.display()
    );
    let col = |name: &str| index(name).map(|k| k * 4);
    let [x, y, z, vx, vy, vz, id] = required.map(|r| col(r).expect("checked above"));
    let (density, layer) = (col("density"), col("layer"));
    let stride = props.len() * 4;
    let body = &bytes[split..];
    // Checked before anything is allocated: a header may declare any count.
    let size = n.checked_mul(stride).filter(|&s| s <= body.len());
    anyhow::ensure!(
        size.is_some(),
        "{}: file is truncated ({} bytes for {n} vertices of {stride} bytes)",
        path.display(),
        body.len(),
    );
    let word = |o: usize| -> [u8; 4] { body[o..o + 4].try_into().expect("4 bytes") };
    let f = |o: usize| f32::from_le_bytes(word(o));
    let u = |o: usize| u32::from_le_bytes(word(o));
    let mut data = PlyData {
        positions: Vec::with_capacity(n),
        velocities: Vec::with_capacity(n),
        densities: density.map(|_| Vec::with_capacity(n)),
        ids: Vec::with_capacity(n),
        layers: layer.map(|_| Vec::with_capacity(n)),
    };
    for i in 0..n {
        let o = i * stride;
        data.positions.push(Vec3::new(f(o + x), f(o + y), f(o + z)));
        data.velocities
            .push(Vec3::new(f(o + vx), f(o + vy), f(o + vz)));
        data.ids.push(u(o + id));
        if let (Some(d), Some(c)) = (data.densities.as_mut(), density) {
            d.push(f(o + c));
        }
        if let (Some(l), Some(c)) = (data.layers.as_mut(), layer) {
            let value = u(o + c);
            l.push(u16::try_from(value).with_context(|| {
                format!(
                    "{}: layer {value} of vertex {i} is out of range",
                    path.display()
                )
            })?);
        }
    }
    Ok(data)
}

/// Write target particles (all layers) as `targets/NNNN.ply` does.
pub fn write_targets(path: &Path, t: &TargetParticles) -> Result<()> {
    write_ply(
        path,
        &PlyParticles {
            positions: &t.positions,
            velocities: &t.velocities,
            densities: None,
            ids: &t.ids,
            layers: Some(&t.layers),
        },
    )
}

/// Write fluid particles as `fluid/NNNN.ply` does.
pub fn write_fluid(path: &Path, f: &sph_core::FluidParticles) -> Result<()> {
    write_ply(
        path,
        &PlyParticles {
            positions: &f.positions,
            velocities: &f.velocities,
            densities: Some(&f.densities),
            ids: &f.ids,
            layers: None,
        },
    )
}

/// Read the target particles `targets/NNNN.ply` of a result folder.
pub fn read_targets(path: &Path) -> Result<TargetParticles> {
    let data = read_ply(path)?;
    let n = data.positions.len();
    Ok(TargetParticles {
        positions: data.positions,
        velocities: data.velocities,
        ids: data.ids,
        layers: data.layers.unwrap_or_else(|| vec![0; n]),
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
        for (den, layers) in [
            (None, Some(vec![0u16, 3])),
            (Some(vec![1000.0f32, 998.5]), None),
        ] {
            let path = dir.path().join("p.ply");
            let parts = PlyParticles {
                positions: &pos,
                velocities: &vel,
                densities: den.as_deref(),
                ids: &ids,
                layers: layers.as_deref(),
            };
            write_ply(&path, &parts).unwrap();
            let back = read_ply(&path).unwrap();
            assert_eq!(back.positions, pos);
            assert_eq!(back.velocities, vel);
            assert_eq!(back.densities, den);
            assert_eq!(back.ids, ids);
            assert_eq!(back.layers, layers);
            let size = std::fs::metadata(&path).unwrap().len() as usize;
            let stride = 32;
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
                layers: None,
            },
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
        let err = read_ply(&path).unwrap_err().to_string();
        assert!(err.contains("truncated"), "{err}");
    }
}
