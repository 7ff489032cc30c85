//! NumPy `.npy` files of `float32` grids (height fields and surface maps), through `npyz`:
//! `numpy.load` reads them as `(rows, cols)` arrays, row 0 first.

use npyz::WriterBuilder;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Why a `.npy` grid could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NpyError {
    /// The values do not fill the shape.
    #[error("{values} values do not make a {rows}×{cols} array")]
    Shape {
        /// Values given.
        values: usize,
        /// Rows asked for.
        rows: usize,
        /// Columns asked for.
        cols: usize,
    },
    /// The file system or the encoder refused (`action` is "create", "write" or "read").
    #[error("cannot {action} {path}")]
    Io {
        /// What was tried.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a 2D C-order `float32` array that fits in it.
    #[error("{path}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

/// Write a `rows × cols` row-major `float32` array (C order).
pub fn write_npy_f32(path: &Path, rows: usize, cols: usize, data: &[f32]) -> Result<(), NpyError> {
    if data.len() != rows * cols {
        return Err(NpyError::Shape {
            values: data.len(),
            rows,
            cols,
        });
    }
    let io = |action| {
        move |source| NpyError::Io {
            action,
            path: path.to_path_buf(),
            source,
        }
    };
    let file = std::fs::File::create(path).map_err(io("create"))?;
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[rows as u64, cols as u64])
        .writer(BufWriter::new(file))
        .begin_nd()
        .map_err(io("write"))?;
    writer
        .extend(data.iter().copied())
        .and_then(|()| writer.finish())
        .map_err(io("write"))
}

/// Read a 2D `float32` array: `(rows, cols, row-major data)`.
pub fn read_npy_f32(path: &Path) -> Result<(usize, usize, Vec<f32>), NpyError> {
    let invalid = |reason: String| NpyError::Invalid {
        path: path.to_path_buf(),
        reason,
    };
    let bytes = std::fs::read(path).map_err(|source| NpyError::Io {
        action: "read",
        path: path.to_path_buf(),
        source,
    })?;
    let npy =
        npyz::NpyFile::new(&bytes[..]).map_err(|e| invalid(format!("not a .npy file ({e})")))?;
    let shape = npy.shape().to_vec();
    if shape.len() != 2 {
        return Err(invalid(format!(
            "expected a 2D array, found shape {shape:?}"
        )));
    }
    if npy.order() != npyz::Order::C {
        return Err(invalid("only C-order arrays are supported".into()));
    }
    // Checked before the array is allocated: a header may declare any shape.
    let values = shape[0].checked_mul(shape[1]);
    if values.is_none_or(|n| n.saturating_mul(4) > bytes.len() as u64) {
        return Err(invalid(format!(
            "the header declares {}×{} values, more than the file holds",
            shape[0], shape[1]
        )));
    }
    let data: Vec<f32> = npy
        .into_vec()
        .map_err(|e| invalid(format!("not a float32 array ({e})")))?;
    Ok((shape[0] as usize, shape[1] as usize, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_shape_values_and_nan() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.npy");
        let data: Vec<f32> = (0..12).map(|i| i as f32 * 0.5).chain([f32::NAN]).collect();
        assert!(write_npy_f32(&path, 3, 4, &data).is_err());
        write_npy_f32(&path, 3, 4, &data[..12]).unwrap();
        let (r, c, back) = read_npy_f32(&path).unwrap();
        assert_eq!((r, c), (3, 4));
        assert_eq!(back, &data[..12]);
        let mut with_nan = data[..12].to_vec();
        with_nan[5] = f32::NAN;
        write_npy_f32(&path, 4, 3, &with_nan).unwrap();
        let (r, c, back) = read_npy_f32(&path).unwrap();
        assert_eq!((r, c), (4, 3));
        assert!(back[5].is_nan() && back[4] == with_nan[4]);
        // numpy's header: magic, version, then a dict with the dtype and the shape.
        let bytes = std::fs::read(&path).unwrap();
        let header = String::from_utf8_lossy(&bytes[..128]);
        assert!(bytes.starts_with(b"\x93NUMPY"));
        assert!(
            header.contains("'descr': '<f4'") && header.contains("'shape': (4, 3"),
            "{header}"
        );
    }

    #[test]
    fn a_header_declaring_more_values_than_the_file_holds_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.npy");
        let mut header =
            "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000, 1000000), }".to_string();
        while !(10 + header.len() + 1).is_multiple_of(64) {
            header.push(' ');
        }
        header.push('\n');
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(&[0u8; 16]);
        std::fs::write(&path, &bytes).unwrap();
        let err = read_npy_f32(&path).unwrap_err().to_string();
        assert!(err.contains("more than the file holds"), "{err}");
    }
}
