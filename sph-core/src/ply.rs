//! Binary little-endian PLY particle files, as Blender, Houdini and ParaView read them.
//!
//! Vertex properties written: `x y z` (float), `vx vy vz` (float), then optional `density`
//! (float), then `id` (uint), then optional `layer` (uint: a guiding target's layer, 0 =
//! surface), every value 4 bytes, little endian. The reader finds properties by name and reads
//! each by its declared type, and refuses a file whose size does not match its header.

use crate::{FluidParticles, Vec3};
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};

/// Why a particle file could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlyError {
    /// The particle arrays passed to [`write_ply`] differ in length.
    #[error("particle arrays of different lengths")]
    LengthMismatch,
    /// The file system refused (`action` is "create", "write" or "read").
    #[error("cannot {action} {path}")]
    Io {
        /// What was tried.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a particle PLY this reader accepts (`reason` says why).
    #[error("cannot read {path}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

/// What went wrong inside the reader, before the path is attached.
enum Failure {
    Io(std::io::Error),
    Bad(String),
}

impl From<std::io::Error> for Failure {
    fn from(e: std::io::Error) -> Self {
        Self::Io(e)
    }
}

macro_rules! bad {
    ($($t:tt)*) => { Failure::Bad(format!($($t)*)) };
}

macro_rules! ensure {
    ($cond:expr, $($t:tt)*) => { if !$cond { return Err(bad!($($t)*)); } };
}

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
pub fn write_ply(path: &Path, particles: &PlyParticles<'_>) -> Result<(), PlyError> {
    let n = particles.positions.len();
    if !(particles.velocities.len() == n
        && particles.ids.len() == n
        && particles.densities.is_none_or(|d| d.len() == n)
        && particles.layers.is_none_or(|l| l.len() == n))
    {
        return Err(PlyError::LengthMismatch);
    }
    let io = |action| {
        move |source| PlyError::Io {
            action,
            path: path.to_path_buf(),
            source,
        }
    };
    let file = std::fs::File::create(path).map_err(io("create"))?;
    write_body(BufWriter::new(file), particles).map_err(io("write"))
}

fn write_body(mut w: impl Write, particles: &PlyParticles<'_>) -> std::io::Result<()> {
    let n = particles.positions.len();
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

/// Largest PLY header read (bytes); a real header is a few hundred.
const MAX_HEADER: usize = 64 * 1024;

/// A scalar property type of the PLY format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PlyType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl PlyType {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Self::F32 | Self::F64)
    }

    /// The value at the start of `b` (little endian), widened to f64 (exact for every type).
    fn read(self, b: &[u8]) -> f64 {
        let a = |n: usize| -> [u8; 8] {
            let mut w = [0u8; 8];
            w[..n].copy_from_slice(&b[..n]);
            w
        };
        let w = a(self.size());
        match self {
            Self::I8 => f64::from(w[0] as i8),
            Self::U8 => f64::from(w[0]),
            Self::I16 => f64::from(i16::from_le_bytes([w[0], w[1]])),
            Self::U16 => f64::from(u16::from_le_bytes([w[0], w[1]])),
            Self::I32 => f64::from(i32::from_le_bytes([w[0], w[1], w[2], w[3]])),
            Self::U32 => f64::from(u32::from_le_bytes([w[0], w[1], w[2], w[3]])),
            Self::F32 => f64::from(f32::from_le_bytes([w[0], w[1], w[2], w[3]])),
            Self::F64 => f64::from_le_bytes(w),
        }
    }
}

/// The vertex layout a header declares.
struct Header {
    len: usize,
    vertices: u64,
    /// `(name, type, byte offset in a vertex)`.
    props: Vec<(String, PlyType, usize)>,
    stride: usize,
}

fn parse_header(bytes: &[u8]) -> Result<Header, Failure> {
    let end = b"end_header\n";
    let len = bytes
        .windows(end.len())
        .position(|w| w == end)
        .ok_or_else(|| bad!("not a PLY file (no end_header in its first 64 KiB)"))?
        + end.len();
    let text =
        std::str::from_utf8(&bytes[..len]).map_err(|_| bad!("the PLY header is not text"))?;
    let mut lines = text.lines();
    ensure!(
        lines.next() == Some("ply"),
        "not a PLY file (no `ply` line)"
    );
    let (mut format, mut vertices, mut in_vertex) = (None, None, false);
    let (mut props, mut stride) = (Vec::new(), 0usize);
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["format", f, v] => format = Some(((*f).to_string(), (*v).to_string())),
            ["comment", ..] | ["obj_info", ..] | [] | ["end_header"] => {}
            ["element", name, count] => {
                ensure!(
                    *name == "vertex" && vertices.is_none(),
                    "element `{name}`: only one `vertex` element is supported"
                );
                vertices = Some(
                    count
                        .parse::<u64>()
                        .map_err(|_| bad!("bad vertex count {count:?}"))?,
                );
                in_vertex = true;
            }
            ["property", "list", ..] => {
                return Err(bad!(
                    "list properties are not supported in particle files ({line:?})"
                ));
            }
            ["property", ty, name] => {
                ensure!(in_vertex, "property {name:?} before the vertex element");
                let ty = PlyType::parse(ty)
                    .ok_or_else(|| bad!("property {name:?} has an unknown type {ty:?}"))?;
                ensure!(
                    props.iter().all(|(n, _, _)| n != name),
                    "property {name:?} is declared twice"
                );
                props.push(((*name).to_string(), ty, stride));
                stride += ty.size();
            }
            _ => return Err(bad!("unexpected header line {line:?}")),
        }
    }
    match format {
        Some((f, v)) if f == "binary_little_endian" && v == "1.0" => {}
        Some((f, v)) => {
            return Err(bad!(
                "format {f} {v}: only binary_little_endian 1.0 PLY is supported"
            ));
        }
        None => return Err(bad!("the PLY header has no format line")),
    }
    Ok(Header {
        len,
        vertices: vertices.ok_or_else(|| bad!("the PLY header declares no vertex element"))?,
        props,
        stride,
    })
}

/// Read a binary little-endian particle PLY: `x y z vx vy vz id` are required, `density` and
/// `layer` optional; every property is read by the type its header declares (`float`,
/// `double`, `int`, `uint`, `uchar`, … in any order), `id` and `layer` must be integers. The
/// file's size must be exactly the header plus the declared vertices (checked before anything
/// is allocated), and every position, velocity and density must be finite.
pub fn read_ply(path: &Path) -> Result<PlyData, PlyError> {
    read_ply_inner(path).map_err(|f| match f {
        Failure::Io(source) => PlyError::Io {
            action: "read",
            path: path.to_path_buf(),
            source,
        },
        Failure::Bad(reason) => PlyError::Invalid {
            path: path.to_path_buf(),
            reason,
        },
    })
}

fn read_ply_inner(path: &Path) -> Result<PlyData, Failure> {
    let mut file = std::fs::File::open(path)?;
    let file_len = file.metadata()?.len();
    let mut head = Vec::with_capacity(MAX_HEADER.min(file_len as usize));
    Read::by_ref(&mut file)
        .take(MAX_HEADER as u64)
        .read_to_end(&mut head)?;
    let header = parse_header(&head)?;
    let names: Vec<&str> = header.props.iter().map(|(n, _, _)| n.as_str()).collect();
    let prop = |name: &str| {
        header
            .props
            .iter()
            .find(|(n, _, _)| n == name)
            .map(|(_, t, o)| (*t, *o))
    };
    let required = ["x", "y", "z", "vx", "vy", "vz", "id"];
    let missing: Vec<&str> = required
        .iter()
        .copied()
        .filter(|r| prop(r).is_none())
        .collect();
    ensure!(
        missing.is_empty(),
        "vertex properties {missing:?} are missing (the file has {names:?})"
    );
    let [x, y, z, vx, vy, vz, id] = required.map(|r| prop(r).expect("checked above"));
    let (density, layer) = (prop("density"), prop("layer"));
    for (name, p) in [("id", Some(id)), ("layer", layer)] {
        if let Some((ty, _)) = p {
            ensure!(ty.is_integer(), "property {name} must be an integer type");
        }
    }
    let body_len = (header.stride as u64)
        .checked_mul(header.vertices)
        .ok_or_else(|| {
            bad!("the declared vertex count overflows any file size: the file is truncated or damaged")
        })?;
    let actual = file_len.saturating_sub(header.len as u64);
    ensure!(
        actual == body_len,
        "the header declares {} vertices of {} bytes ({body_len} bytes) but the file holds {actual} \
         bytes after the header ({})",
        header.vertices,
        header.stride,
        if actual < body_len {
            "truncated"
        } else {
            "trailing bytes"
        }
    );
    let n = usize::try_from(header.vertices).map_err(|_| bad!("too many vertices"))?;
    let body_len = usize::try_from(body_len).map_err(|_| bad!("file too large"))?;
    let mut body = head.split_off(header.len.min(head.len()));
    body.reserve_exact(body_len.saturating_sub(body.len()));
    // One byte more than expected, so a file that grew (or a device) is caught, not read.
    let rest = (body_len as u64).saturating_sub(body.len() as u64) + 1;
    file.take(rest).read_to_end(&mut body)?;
    ensure!(body.len() == body_len, "the file changed while it was read");
    let value = |i: usize, (ty, off): (PlyType, usize)| -> f64 {
        ty.read(&body[i * header.stride + off..])
    };
    let vec3 = |i: usize, c: [(PlyType, usize); 3], what: &str| -> Result<Vec3, Failure> {
        let v = Vec3::new(
            value(i, c[0]) as f32,
            value(i, c[1]) as f32,
            value(i, c[2]) as f32,
        );
        ensure!(
            v.iter().all(|c| c.is_finite()),
            "vertex {i} has a non-finite {what} ({}, {}, {})",
            v.x,
            v.y,
            v.z
        );
        Ok(v)
    };
    let int = |i: usize, p: (PlyType, usize), name: &str, max: f64| -> Result<f64, Failure> {
        let v = value(i, p);
        ensure!(
            (0.0..=max).contains(&v),
            "{name} {v} of vertex {i} is out of range"
        );
        Ok(v)
    };
    let mut data = PlyData {
        positions: Vec::with_capacity(n),
        velocities: Vec::with_capacity(n),
        densities: density.map(|_| Vec::with_capacity(n)),
        ids: Vec::with_capacity(n),
        layers: layer.map(|_| Vec::with_capacity(n)),
    };
    for i in 0..n {
        data.positions.push(vec3(i, [x, y, z], "position")?);
        data.velocities.push(vec3(i, [vx, vy, vz], "velocity")?);
        data.ids.push(int(i, id, "id", f64::from(u32::MAX))? as u32);
        if let (Some(d), Some(c)) = (data.densities.as_mut(), density) {
            let v = value(i, c) as f32;
            ensure!(v.is_finite(), "vertex {i} has a non-finite density");
            d.push(v);
        }
        if let (Some(l), Some(c)) = (data.layers.as_mut(), layer) {
            l.push(int(i, c, "layer", f64::from(u16::MAX))? as u16);
        }
    }
    Ok(data)
}

/// Write fluid particles with their densities (the layout of fluidrec's `fluid/NNNN.ply`).
pub fn write_fluid(path: &Path, f: &FluidParticles) -> Result<(), PlyError> {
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

    fn file(dir: &Path, header: &str, body: &[u8]) -> std::path::PathBuf {
        let path = dir.join("h.ply");
        let mut bytes =
            format!("ply\nformat binary_little_endian 1.0\n{header}end_header\n").into_bytes();
        bytes.extend_from_slice(body);
        std::fs::write(&path, bytes).unwrap();
        path
    }

    #[test]
    fn properties_are_read_by_their_declared_types() {
        let dir = tempfile::tempdir().unwrap();
        // Doubles for positions, floats for velocities, a ushort id before them, a uchar layer.
        let header = "element vertex 2\nproperty ushort id\nproperty double x\nproperty double y\n\
                      property double z\nproperty float vx\nproperty float vy\nproperty float vz\n\
                      property uchar layer\n";
        let mut body = Vec::new();
        for (id, p, layer) in [
            (7u16, [0.5f64, -1.25, 2.0], 3u8),
            (65535, [1e-3, 0.0, 9.0], 0),
        ] {
            body.extend_from_slice(&id.to_le_bytes());
            for c in p {
                body.extend_from_slice(&c.to_le_bytes());
            }
            for c in [0.1f32, 0.2, 0.3] {
                body.extend_from_slice(&c.to_le_bytes());
            }
            body.push(layer);
        }
        let back = read_ply(&file(dir.path(), header, &body)).unwrap();
        assert_eq!(back.ids, vec![7, 65535]);
        assert_eq!(back.positions[0], Vec3::new(0.5, -1.25, 2.0));
        assert_eq!(back.positions[1], Vec3::new(1e-3, 0.0, 9.0));
        assert_eq!(back.velocities[1], Vec3::new(0.1, 0.2, 0.3));
        assert_eq!(back.layers, Some(vec![3, 0]));
        assert_eq!(back.densities, None);
    }

    #[test]
    fn a_target_file_without_layers_reads_its_values_correctly() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.ply");
        let pos = vec![Vec3::new(0.1, 0.2, 0.3), Vec3::new(0.4, 0.5, 0.6)];
        write_ply(
            &path,
            &PlyParticles {
                positions: &pos,
                velocities: &pos,
                densities: None,
                ids: &[3, 4],
                layers: None,
            },
        )
        .unwrap();
        let back = read_ply(&path).unwrap();
        assert_eq!(
            (back.positions, back.ids, back.layers),
            (pos, vec![3, 4], None)
        );
    }

    #[test]
    fn headers_that_do_not_match_the_file_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let props = "property float x\nproperty float y\nproperty float z\nproperty float vx\n\
                     property float vy\nproperty float vz\nproperty uint id\n";
        let one = [0u8; 28];
        for (header, body, needle) in [
            // 2^59 vertices: refused from the file size, nothing allocated.
            (
                format!("element vertex 576460752303423488\n{props}"),
                &one[..],
                "truncated",
            ),
            (
                format!("element vertex 18446744073709551615\n{props}"),
                &one[..],
                "overflows",
            ),
            (
                format!("element vertex 0\n{props}"),
                &one[..],
                "trailing bytes",
            ),
            (
                format!("element vertex 1\n{props}"),
                &one[..27],
                "truncated",
            ),
            (
                format!("element vertex 1\n{props}property float layer\n"),
                &[0u8; 32][..],
                "integer",
            ),
            (
                "element vertex 1\nproperty float x\n".to_string(),
                &one[..4],
                "missing",
            ),
            (
                format!("element vertex 1\n{props}property int128 q\n"),
                &one[..],
                "unknown type",
            ),
            (
                format!("element vertex 1\n{props}element face 0\n"),
                &one[..],
                "only one",
            ),
            (
                format!("element vertex x\n{props}"),
                &one[..],
                "bad vertex count",
            ),
        ] {
            let path = file(dir.path(), &header, body);
            let err = read_ply(&path).unwrap_err().to_string();
            assert!(err.contains(needle), "{needle}: {err}");
        }
        let path = dir.path().join("ascii.ply");
        std::fs::write(
            &path,
            "ply\nformat ascii 1.0\nelement vertex 0\nend_header\n",
        )
        .unwrap();
        assert!(
            read_ply(&path)
                .unwrap_err()
                .to_string()
                .contains("only binary")
        );
    }

    #[test]
    fn non_finite_values_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("n.ply");
        let pos = vec![Vec3::new(0.0, f32::NAN, 0.0)];
        write_ply(
            &path,
            &PlyParticles {
                positions: &pos,
                velocities: &[Vec3::zeros()],
                densities: Some(&[1000.0]),
                ids: &[0],
                layers: None,
            },
        )
        .unwrap();
        let err = read_ply(&path).unwrap_err().to_string();
        assert!(err.contains("non-finite position"), "{err}");
    }
}
