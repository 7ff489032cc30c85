//! Transfer curves: from the values a camera or renderer stores to linear radiance.
//!
//! Shape from shading needs image values proportional to radiance. Cameras, renderers and video
//! encoders store them through a non-linear curve (the *transfer function*: sRGB for PNG/JPEG
//! stills, BT.709 for most video). Treated as linear, an sRGB frame compresses the shading
//! contrast (at mid-grey the sRGB decode has slope ≈ 0.77 × value/encoded), which the albedo
//! calibration then turns into wrong wave amplitudes, so frames are decoded when loaded
//! ([`crate::FrameReader`]).
//!
//! [`Transfer`] holds the curves with exact encode/decode pairs; [`TransferDecision`] records
//! which curve was used for an input and why ([`TransferSource`] and a sentence), so a run can
//! report it. Detection ([`detect_png`], [`transfer_from_color_trc`]):
//! - PNG: the colour chunks in the PNG 3 order of precedence — `cICP` (H.273 transfer code),
//!   then `iCCP` (the profile's grey or green tone curve), then `sRGB`, then `gAMA`
//!   (`gAMA` = 1 is linear, `1/g` is a pure power curve with exponent `g`); without any of them
//!   the file is sRGB, whatever its bit depth (16-bit files are linear only when a chunk says
//!   so).
//! - JPEG: sRGB.
//! - Video: the stream's transfer characteristics from `ffprobe` (`color_transfer`: `bt709`
//!   and the curves equal to it, `iec61966-2-1`, `linear`, `gamma22`, `gamma28`, and
//!   `arib-std-b67`, the HLG of phones' HDR video); unknown or missing → sRGB, and PQ
//!   (`smpte2084`, display-referred HDR10) → sRGB with a reason that says to convert it.

use std::fmt;
use std::path::Path;
use std::str::FromStr;

/// A transfer curve between stored (encoded) values `V ∈ [0, 1]` and linear radiance
/// `L ∈ [0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transfer {
    /// IEC 61966-2-1 sRGB: `L = V/12.92` for `V ≤ 0.04045`, else `((V + 0.055)/1.055)^2.4`.
    Srgb,
    /// ITU-R BT.709 (also BT.601, BT.2020 at 10/12 bits): the inverse of the OETF
    /// `V = 4.5 L` for `L < β`, else `α L^0.45 − (α − 1)` with α = 1.099297, β = 0.018054.
    Bt709,
    /// Values are linear already.
    Linear,
    /// A pure power curve `L = V^g` (`g` = 2.2 for a `gAMA` chunk of 1/2.2).
    Gamma(f32),
    /// Hybrid log-gamma (ITU-R BT.2100, ARIB STD-B67; the HDR video of recent phones): the
    /// inverse of the OETF `V = √(3L)` for `L ≤ 1/12`, else `a ln(12L − b) + c`. HLG is
    /// scene-referred, so this gives the scene's relative light, which is what shading needs.
    Hlg,
}

/// BT.2100 HLG `a`.
const HLG_A: f32 = 0.178_832_77;
/// BT.2100 HLG `b = 1 − 4a`.
const HLG_B: f32 = 0.284_668_92;
/// BT.2100 HLG `c = 0.5 − a ln(4a)`.
const HLG_C: f32 = 0.559_910_7;

/// BT.709 α (the exact value that makes the two pieces meet with equal slope).
const BT709_ALPHA: f32 = 1.099_296_8;
/// BT.709 β (linear break point).
const BT709_BETA: f32 = 0.018_053_968;

impl Transfer {
    /// Stored value → linear radiance. Inputs are clamped to `[0, 1]`.
    pub fn decode(self, v: f32) -> f32 {
        let v = v.clamp(0.0, 1.0);
        match self {
            Self::Srgb => {
                if v <= 0.040_45 {
                    v / 12.92
                } else {
                    ((v + 0.055) / 1.055).powf(2.4)
                }
            }
            Self::Bt709 => {
                if v < 4.5 * BT709_BETA {
                    v / 4.5
                } else {
                    ((v + BT709_ALPHA - 1.0) / BT709_ALPHA).powf(1.0 / 0.45)
                }
            }
            Self::Linear => v,
            Self::Gamma(g) => v.powf(g),
            Self::Hlg => {
                if v <= 0.5 {
                    v * v / 3.0
                } else {
                    (((v - HLG_C) / HLG_A).exp() + HLG_B) / 12.0
                }
            }
        }
    }

    /// Linear radiance → stored value (the inverse of [`Transfer::decode`]). Inputs are
    /// clamped to `[0, 1]`.
    pub fn encode(self, l: f32) -> f32 {
        let l = l.clamp(0.0, 1.0);
        match self {
            Self::Srgb => {
                if l <= 0.003_130_8 {
                    12.92 * l
                } else {
                    1.055 * l.powf(1.0 / 2.4) - 0.055
                }
            }
            Self::Bt709 => {
                if l < BT709_BETA {
                    4.5 * l
                } else {
                    BT709_ALPHA * l.powf(0.45) - (BT709_ALPHA - 1.0)
                }
            }
            Self::Linear => l,
            Self::Gamma(g) => l.powf(1.0 / g),
            Self::Hlg => {
                if l <= 1.0 / 12.0 {
                    (3.0 * l).sqrt()
                } else {
                    HLG_A * (12.0 * l - HLG_B).ln() + HLG_C
                }
            }
        }
    }

    /// Decode every value of a slice in place.
    pub fn decode_in_place(self, values: &mut [f32]) {
        if self != Self::Linear {
            values.iter_mut().for_each(|v| *v = self.decode(*v));
        }
    }

    /// Whether the curve's parameters are usable (a gamma exponent finite and in `[0.2, 5]`).
    pub fn is_valid(self) -> bool {
        match self {
            Self::Gamma(g) => g.is_finite() && (0.2..=5.0).contains(&g),
            _ => true,
        }
    }
}

impl fmt::Display for Transfer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Srgb => write!(f, "srgb"),
            Self::Bt709 => write!(f, "bt709"),
            Self::Linear => write!(f, "linear"),
            Self::Gamma(g) => write!(f, "gamma={g}"),
            Self::Hlg => write!(f, "hlg"),
        }
    }
}

/// How to choose the transfer curve of an input.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum TransferChoice {
    /// Detect it from the file (module docs). Default.
    #[default]
    Auto,
    /// Use this curve whatever the file says.
    Fixed(Transfer),
}

impl fmt::Display for TransferChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Auto => write!(f, "auto"),
            Self::Fixed(t) => t.fmt(f),
        }
    }
}

/// A `--transfer` value that is not `auto`, `srgb`, `bt709`, `hlg`, `linear` or `gamma=G`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown transfer curve {0:?}: expected auto, srgb, bt709, hlg, linear or gamma=G \
     with G in [0.2, 5] (e.g. gamma=2.2)"
)]
pub struct ParseTransferError(pub String);

impl FromStr for TransferChoice {
    type Err = ParseTransferError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim().to_ascii_lowercase();
        let fixed = match t.as_str() {
            "auto" => return Ok(Self::Auto),
            "srgb" | "iec61966-2-1" => Transfer::Srgb,
            "bt709" | "rec709" => Transfer::Bt709,
            "hlg" | "arib-std-b67" => Transfer::Hlg,
            "linear" => Transfer::Linear,
            other => {
                let g = other
                    .strip_prefix("gamma=")
                    .and_then(|g| g.trim().parse::<f32>().ok())
                    .map(Transfer::Gamma)
                    .filter(|g| g.is_valid());
                g.ok_or_else(|| ParseTransferError(s.to_string()))?
            }
        };
        Ok(Self::Fixed(fixed))
    }
}

/// Where a transfer decision came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum TransferSource {
    /// Given by the caller ([`TransferChoice::Fixed`]).
    Given,
    /// Read from the file's metadata (a PNG colour chunk, a video stream's `color_trc`).
    Metadata,
    /// No usable metadata: the format's convention (sRGB).
    Default,
}

impl TransferSource {
    /// A short lower-case name (`given`, `metadata`, `default`) for reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Given => "given",
            Self::Metadata => "metadata",
            Self::Default => "default",
        }
    }
}

/// The transfer curve used for an input, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferDecision {
    /// The curve frames are decoded with.
    pub transfer: Transfer,
    /// Where it came from.
    pub source: TransferSource,
    /// One sentence naming the evidence (e.g. "PNG gAMA chunk 1.00000 (linear)").
    pub reason: String,
}

impl TransferDecision {
    fn new(transfer: Transfer, source: TransferSource, reason: impl Into<String>) -> Self {
        Self {
            transfer,
            source,
            reason: reason.into(),
        }
    }

    /// The decision for a curve given by the caller.
    pub fn given(transfer: Transfer) -> Self {
        Self::new(
            transfer,
            TransferSource::Given,
            format!("given as {transfer}"),
        )
    }
}

/// The curve of an H.273 `TransferCharacteristics` code (PNG `cICP`), if we decode it.
fn h273_transfer(code: u8) -> Option<Transfer> {
    match code {
        // BT.709, BT.601 (6), BT.2020 10/12-bit (14, 15) share one curve.
        1 | 6 | 14 | 15 => Some(Transfer::Bt709),
        4 => Some(Transfer::Gamma(2.2)),
        5 => Some(Transfer::Gamma(2.8)),
        8 => Some(Transfer::Linear),
        13 => Some(Transfer::Srgb),
        18 => Some(Transfer::Hlg),
        _ => None,
    }
}

/// Classify a pure power exponent: 1 → linear, else `Gamma(g)`.
fn power_curve(g: f32) -> Transfer {
    if (g - 1.0).abs() < 0.01 {
        Transfer::Linear
    } else {
        Transfer::Gamma(g)
    }
}

fn be_u32(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_be_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

fn be_u16(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_be_bytes(b.get(at..at + 2)?.try_into().ok()?))
}

/// The tone curve of an ICC profile (the `kTRC` grey curve, else `gTRC`), as far as it is a
/// curve we know: identity, a pure power, the sRGB parametric curve, or a sampled table close
/// to one of them.
fn icc_transfer(profile: &[u8]) -> Option<(Transfer, String)> {
    let count = be_u32(profile, 128)? as usize;
    let mut trc = None;
    for sig in [b"kTRC", b"gTRC"] {
        for i in 0..count.min(256) {
            let at = 132 + 12 * i;
            if profile.get(at..at + 4)? == sig {
                let off = be_u32(profile, at + 4)? as usize;
                let len = be_u32(profile, at + 8)? as usize;
                trc = Some((sig, profile.get(off..off.checked_add(len)?)?));
                break;
            }
        }
        if trc.is_some() {
            break;
        }
    }
    let (sig, tag) = trc?;
    let name = String::from_utf8_lossy(sig).into_owned();
    match tag.get(0..4)? {
        b"curv" => {
            let n = be_u32(tag, 8)? as usize;
            match n {
                0 => Some((Transfer::Linear, format!("ICC {name} identity curve"))),
                1 => {
                    let g = f32::from(be_u16(tag, 12)?) / 256.0;
                    Some((power_curve(g), format!("ICC {name} power curve {g:.3}")))
                }
                _ => {
                    // A sampled table: match it against the known curves at a few points.
                    let at = |x: f32| {
                        let i = ((x * (n - 1) as f32).round() as usize).min(n - 1);
                        be_u16(tag, 12 + 2 * i).map(|v| f32::from(v) / 65535.0)
                    };
                    let xs = [0.1f32, 0.3, 0.5, 0.7, 0.9];
                    let ys: Vec<f32> = xs.iter().map(|&x| at(x)).collect::<Option<_>>()?;
                    let fits = |t: Transfer| {
                        xs.iter()
                            .zip(&ys)
                            .all(|(&x, &y)| (t.decode(x) - y).abs() < 0.01)
                    };
                    let known = [Transfer::Srgb, Transfer::Bt709, Transfer::Linear];
                    if let Some(t) = known.into_iter().find(|&t| fits(t)) {
                        return Some((t, format!("ICC {name} table of {n} points matches {t}")));
                    }
                    // Otherwise the power that fits at mid-grey.
                    let g = ys[2].max(1e-6).ln() / 0.5f32.ln();
                    let t = power_curve(g);
                    fits(t).then(|| (t, format!("ICC {name} table of {n} points ≈ power {g:.3}")))
                }
            }
        }
        b"para" => {
            let kind = be_u16(tag, 8)?;
            let fixed = |k: usize| be_u32(tag, 12 + 4 * k).map(|v| v as i32 as f32 / 65536.0);
            let g = fixed(0)?;
            match kind {
                0 => Some((power_curve(g), format!("ICC {name} power curve {g:.3}"))),
                3 | 4 if (g - 2.4).abs() < 0.01 && (fixed(1)? - 1.0 / 1.055).abs() < 1e-3 => {
                    Some((Transfer::Srgb, format!("ICC {name} sRGB parametric curve")))
                }
                3 | 4 if (g - 1.0 / 0.45).abs() < 0.01 => Some((
                    Transfer::Bt709,
                    format!("ICC {name} BT.709 parametric curve"),
                )),
                _ => None,
            }
        }
        _ => None,
    }
}

/// The transfer curve a PNG file declares (module docs), from its header chunks.
///
/// Errors are the file's read/decode errors as text (the caller wraps them).
pub fn detect_png(path: &Path) -> Result<TransferDecision, String> {
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let decoder = png::Decoder::new(std::io::BufReader::new(file));
    let reader = decoder.read_info().map_err(|e| e.to_string())?;
    let info = reader.info();
    let bits = match info.bit_depth {
        png::BitDepth::Sixteen => "16-bit",
        _ => "8-bit",
    };
    Ok(decide_png(
        bits,
        info.coding_independent_code_points
            .map(|c| c.transfer_function),
        info.icc_profile.as_deref(),
        info.srgb.is_some(),
        info.gama_chunk.map(png::ScaledFloat::into_value),
    ))
}

/// PNG decision from the chunk contents (precedence cICP > iCCP > sRGB > gAMA > default).
fn decide_png(
    bits: &str,
    cicp: Option<u8>,
    icc: Option<&[u8]>,
    srgb: bool,
    gama: Option<f32>,
) -> TransferDecision {
    use TransferSource::{Default, Metadata};
    let mut ignored = Vec::new();
    if let Some(code) = cicp {
        match h273_transfer(code) {
            Some(t) => {
                return TransferDecision::new(
                    t,
                    Metadata,
                    format!("{bits} PNG cICP chunk: transfer code {code} ({t})"),
                );
            }
            None => ignored.push(format!("cICP transfer code {code} not supported")),
        }
    }
    if let Some(profile) = icc {
        match icc_transfer(profile) {
            Some((t, what)) => {
                return TransferDecision::new(
                    t,
                    Metadata,
                    format!("{bits} PNG iCCP chunk: {what}"),
                );
            }
            None => ignored.push("iCCP profile with a tone curve we do not read".to_string()),
        }
    }
    let also = if ignored.is_empty() {
        String::new()
    } else {
        format!(" ({} ignored)", ignored.join(", "))
    };
    if srgb {
        return TransferDecision::new(
            Transfer::Srgb,
            Metadata,
            format!("{bits} PNG sRGB chunk{also}"),
        );
    }
    if let Some(g) = gama.filter(|g| *g > 0.0) {
        let t = power_curve(1.0 / g);
        return TransferDecision::new(
            t,
            Metadata,
            format!("{bits} PNG gAMA chunk {g:.5} ({t}){also}"),
        );
    }
    TransferDecision::new(
        Transfer::Srgb,
        Default,
        format!("{bits} PNG without colour chunks: sRGB assumed{also}"),
    )
}

/// The decision for a JPEG file: sRGB (JPEG stills are sRGB by convention).
pub fn detect_jpeg() -> TransferDecision {
    TransferDecision::new(
        Transfer::Srgb,
        TransferSource::Default,
        "JPEG: sRGB assumed (the format's convention)",
    )
}

/// The decision for a video stream from its `ffprobe` `color_trc` value (module docs).
pub fn transfer_from_color_trc(color_trc: Option<&str>) -> TransferDecision {
    let trc = color_trc.map(|s| s.trim().to_ascii_lowercase());
    let t = match trc.as_deref() {
        Some("bt709" | "smpte170m" | "bt470bg" | "bt2020-10" | "bt2020-12" | "smpte240m") => {
            Some(Transfer::Bt709)
        }
        Some("iec61966-2-1" | "iec61966_2_1") => Some(Transfer::Srgb),
        Some("linear") => Some(Transfer::Linear),
        Some("arib-std-b67") => Some(Transfer::Hlg),
        Some("gamma22" | "bt470m") => Some(Transfer::Gamma(2.2)),
        Some("gamma28") => Some(Transfer::Gamma(2.8)),
        _ => None,
    };
    match (t, trc) {
        (Some(t), Some(name)) => TransferDecision::new(
            t,
            TransferSource::Metadata,
            format!("video stream color_trc {name} ({t})"),
        ),
        (_, name) => TransferDecision::new(
            Transfer::Srgb,
            TransferSource::Default,
            match name.as_deref() {
                // Display-referred absolute luminance: no scene-relative decode exists without
                // the grading, so say what to do instead of guessing quietly.
                Some("smpte2084") => "video stream color_trc smpte2084 (PQ, HDR10) is not \
                                      decoded: sRGB assumed; convert the video to SDR or give \
                                      --transfer"
                    .to_string(),
                _ => format!(
                    "video stream color_trc {}: sRGB assumed",
                    name.unwrap_or_else(|| "missing".to_string())
                ),
            },
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CURVES: [Transfer; 6] = [
        Transfer::Srgb,
        Transfer::Bt709,
        Transfer::Linear,
        Transfer::Gamma(2.2),
        Transfer::Gamma(1.8),
        Transfer::Hlg,
    ];

    #[test]
    fn every_curve_round_trips() {
        for t in CURVES {
            for i in 0..=1000 {
                let x = i as f32 / 1000.0;
                let back = t.decode(t.encode(x));
                assert!((back - x).abs() < 2e-6, "{t}: {x} -> {back}");
                let back = t.encode(t.decode(x));
                assert!((back - x).abs() < 2e-6, "{t}: {x} -> {back}");
            }
            assert_eq!(t.decode(0.0), 0.0);
            assert!((t.decode(1.0) - 1.0).abs() < 1e-6, "{t}");
        }
    }

    #[test]
    fn curves_are_continuous_at_their_break_points() {
        let e = 1e-5;
        for (t, b) in [
            (Transfer::Srgb, 0.04045f32),
            (Transfer::Bt709, 4.5 * BT709_BETA),
            (Transfer::Hlg, 0.5),
        ] {
            assert!((t.decode(b - e) - t.decode(b + e)).abs() < 1e-5, "{t}");
        }
        // Reference values: sRGB 0.5 → 0.214041, BT.709 0.5 → 0.259719.
        assert!((Transfer::Srgb.decode(0.5) - 0.214_041).abs() < 1e-5);
        assert!((Transfer::Bt709.decode(0.5) - 0.259_719).abs() < 1e-5);
        // HLG: V = 0.5 is L = 1/12 (BT.2100), and 75 % HLG (V = 0.75) is L ≈ 0.2647.
        assert!((Transfer::Hlg.decode(0.5) - 1.0 / 12.0).abs() < 1e-7);
        assert!((Transfer::Hlg.decode(0.75) - 0.264_7).abs() < 1e-3);
    }

    #[test]
    fn parse_accepts_the_documented_values_only() {
        assert_eq!("auto".parse::<TransferChoice>(), Ok(TransferChoice::Auto));
        assert_eq!(
            "sRGB".parse::<TransferChoice>(),
            Ok(TransferChoice::Fixed(Transfer::Srgb))
        );
        assert_eq!(
            "gamma=2.2".parse::<TransferChoice>(),
            Ok(TransferChoice::Fixed(Transfer::Gamma(2.2)))
        );
        for bad in ["gamma=0", "gamma=x", "gamma=-1", "log", ""] {
            let e = bad.parse::<TransferChoice>().unwrap_err();
            assert!(e.to_string().contains("gamma=G"), "{e}");
        }
        for t in CURVES {
            let s = TransferChoice::Fixed(t).to_string();
            assert_eq!(
                s.parse::<TransferChoice>(),
                Ok(TransferChoice::Fixed(t)),
                "{s}"
            );
        }
    }

    #[test]
    fn color_trc_names_map_to_curves() {
        assert_eq!(
            transfer_from_color_trc(Some("bt709")).transfer,
            Transfer::Bt709
        );
        let d = transfer_from_color_trc(Some("iec61966-2-1"));
        assert_eq!(
            (d.transfer, d.source),
            (Transfer::Srgb, TransferSource::Metadata)
        );
        assert_eq!(
            transfer_from_color_trc(Some("linear")).transfer,
            Transfer::Linear
        );
        assert_eq!(
            transfer_from_color_trc(Some("arib-std-b67")).transfer,
            Transfer::Hlg
        );
        let pq = transfer_from_color_trc(Some("smpte2084"));
        assert!(
            pq.reason.contains("PQ") && pq.reason.contains("--transfer"),
            "{}",
            pq.reason
        );
        for unknown in [Some("unknown"), Some("smpte2084"), None] {
            let d = transfer_from_color_trc(unknown);
            assert_eq!(
                (d.transfer, d.source),
                (Transfer::Srgb, TransferSource::Default)
            );
            assert!(d.reason.contains("sRGB assumed"), "{}", d.reason);
        }
    }

    #[test]
    fn png_chunk_precedence() {
        let d = decide_png("8-bit", None, None, false, None);
        assert_eq!(
            (d.transfer, d.source),
            (Transfer::Srgb, TransferSource::Default)
        );
        let d = decide_png("16-bit", None, None, false, Some(1.0));
        assert_eq!(d.transfer, Transfer::Linear);
        let d = decide_png("8-bit", None, None, false, Some(1.0 / 2.2));
        assert!(matches!(d.transfer, Transfer::Gamma(g) if (g - 2.2).abs() < 1e-3));
        // sRGB beats gAMA, cICP beats both.
        let d = decide_png("8-bit", None, None, true, Some(1.0));
        assert_eq!(d.transfer, Transfer::Srgb);
        let d = decide_png("8-bit", Some(8), None, true, Some(0.45));
        assert_eq!(d.transfer, Transfer::Linear);
        // An unsupported cICP code falls through and is named.
        let d = decide_png("8-bit", Some(16), None, false, None);
        assert_eq!(d.transfer, Transfer::Srgb);
        assert!(d.reason.contains("cICP transfer code 16"), "{}", d.reason);
    }

    /// A minimal ICC profile with one `kTRC` tag.
    fn icc_with(tag: &[u8]) -> Vec<u8> {
        let mut p = vec![0u8; 128];
        p.extend_from_slice(&1u32.to_be_bytes());
        p.extend_from_slice(b"kTRC");
        p.extend_from_slice(&144u32.to_be_bytes());
        p.extend_from_slice(&(tag.len() as u32).to_be_bytes());
        p.extend_from_slice(tag);
        p
    }

    #[test]
    fn icc_tone_curves_are_read() {
        let mut identity = b"curv\0\0\0\0".to_vec();
        identity.extend_from_slice(&0u32.to_be_bytes());
        assert_eq!(
            icc_transfer(&icc_with(&identity)).unwrap().0,
            Transfer::Linear
        );
        let mut power = b"curv\0\0\0\0".to_vec();
        power.extend_from_slice(&1u32.to_be_bytes());
        power.extend_from_slice(&((2.2f32 * 256.0).round() as u16).to_be_bytes());
        let t = icc_transfer(&icc_with(&power)).unwrap().0;
        assert!(
            matches!(t, Transfer::Gamma(g) if (g - 2.2).abs() < 0.01),
            "{t:?}"
        );
        let mut table = b"curv\0\0\0\0".to_vec();
        table.extend_from_slice(&1024u32.to_be_bytes());
        for i in 0..1024 {
            let v = Transfer::Srgb.decode(i as f32 / 1023.0);
            table.extend_from_slice(&((v * 65535.0).round() as u16).to_be_bytes());
        }
        assert_eq!(icc_transfer(&icc_with(&table)).unwrap().0, Transfer::Srgb);
        let mut para = b"para\0\0\0\0\0\x03\0\0".to_vec();
        for v in [2.4f32, 1.0 / 1.055, 0.055 / 1.055, 1.0 / 12.92, 0.04045] {
            para.extend_from_slice(&((v * 65536.0).round() as i32).to_be_bytes());
        }
        assert_eq!(icc_transfer(&icc_with(&para)).unwrap().0, Transfer::Srgb);
        assert!(icc_transfer(&[0u8; 10]).is_none());
    }
}
