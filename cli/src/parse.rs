//! The command line's value parsers, shared by every command's options: one syntax for number
//! lists and frame ranges everywhere.

/// `N` comma-separated finite numbers, e.g. `0.5,0,0.86`.
pub fn floats<const N: usize>(s: &str) -> Result<[f32; N], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!("expected {N} comma-separated numbers, got `{s}`"));
    }
    let mut out = [0.0; N];
    for (o, p) in out.iter_mut().zip(parts) {
        *o = p
            .parse::<f32>()
            .map_err(|e| format!("`{p}` is not a number ({e})"))?;
        if !o.is_finite() {
            return Err(format!("`{p}` is not finite"));
        }
    }
    Ok(out)
}

/// A frame range `START..END` (0-based, END exclusive; either side may be empty: `..END`
/// starts at 0, `START..` runs to the end).
pub fn frame_range(s: &str) -> Result<(usize, Option<usize>), String> {
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| format!("expected START..END, START.. or ..END, got `{s}`"))?;
    let index = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|e| format!("`{t}` is not a frame index ({e})"))
    };
    let start = if a.trim().is_empty() { 0 } else { index(a)? };
    let end = if b.trim().is_empty() {
        None
    } else {
        Some(index(b)?)
    };
    Ok((start, end))
}

/// A frame size `COLSxROWS`, e.g. `176x144`.
pub fn size(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s
        .split_once('x')
        .ok_or_else(|| format!("expected COLSxROWS, got `{s}`"))?;
    let number = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|e| format!("`{t}` is not a pixel count ({e})"))
    };
    Ok((number(a)?, number(b)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_syntaxes_parse_and_refuse_with_a_message() {
        assert_eq!(floats::<3>("0.5, 0,0.86"), Ok([0.5, 0.0, 0.86]));
        assert!(floats::<3>("1,2").unwrap_err().contains("expected 3"));
        assert!(floats::<2>("1,NaN").unwrap_err().contains("not finite"));
        assert!(
            floats::<2>("1,x")
                .unwrap_err()
                .contains("`x` is not a number")
        );
        assert_eq!(frame_range("3..10"), Ok((3, Some(10))));
        assert_eq!(frame_range("..10"), Ok((0, Some(10))));
        assert_eq!(frame_range("3.."), Ok((3, None)));
        assert_eq!(frame_range(".."), Ok((0, None)));
        assert!(frame_range("3-10").unwrap_err().contains("START..END"));
        assert!(
            frame_range("a..3")
                .unwrap_err()
                .contains("`a` is not a frame index")
        );
        assert_eq!(size("176x144"), Ok((176, 144)));
        assert!(size("176").is_err());
    }
}
