//! Synthetic textured frames under known affine motion, with exact ground truth.
//!
//! The texture is smoothed white noise in its random-Fourier form: a sum of cosines whose
//! frequencies are drawn from the Gaussian spectrum of a Gaussian-smoothed noise of correlation
//! length `sigma`. An affine motion of such a sum is again such a sum (rotated/scaled
//! frequencies, shifted phases), so both frames are evaluated exactly, with no interpolation,
//! and separably (`cos(a·x + b·y + φ)` from per-column and per-row tables).

#![allow(dead_code)] // shared by the test binary and the bench; each uses a subset

use optflow::{Flow, Image};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Width and height of the CIF frames of the issue.
pub const CIF: (usize, usize) = (352, 288);

/// A random band-limited texture: `sum_k cos(wx_k·x + wy_k·y + phi_k)`.
#[derive(Clone, Debug)]
pub struct Texture {
    wx: Vec<f64>,
    wy: Vec<f64>,
    phi: Vec<f64>,
}

impl Texture {
    /// `components` cosines with a spectrum like Gaussian-smoothed noise of std `sigma` px.
    pub fn smoothed_noise(seed: u64, sigma: f64, components: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut gauss = move || {
            // Box–Muller.
            let a: f64 = rng.random::<f64>().max(1e-12);
            let b: f64 = rng.random::<f64>();
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        let mut t = Texture {
            wx: Vec::new(),
            wy: Vec::new(),
            phi: Vec::new(),
        };
        for _ in 0..components {
            t.wx.push(gauss() / sigma);
            t.wy.push(gauss() / sigma);
            t.phi.push(gauss() * 10.0);
        }
        t
    }

    /// Renders `T(A·p + b)` at every pixel `p = (x, y)`, scaled to `[0, 255]`-ish.
    fn render(&self, (w, h): (usize, usize), a: [[f64; 2]; 2], b: [f64; 2]) -> Image {
        let mut acc = vec![0.0f64; w * h];
        let mut cx = vec![0.0; w];
        let mut sx = vec![0.0; w];
        for k in 0..self.wx.len() {
            // ω·(A p + b) + φ = (Aᵀω)·p + ω·b + φ.
            let (ox, oy) = (self.wx[k], self.wy[k]);
            let px = a[0][0] * ox + a[1][0] * oy;
            let py = a[0][1] * ox + a[1][1] * oy;
            let phase = ox * b[0] + oy * b[1] + self.phi[k];
            for x in 0..w {
                let t = px * x as f64 + phase;
                cx[x] = t.cos();
                sx[x] = t.sin();
            }
            for y in 0..h {
                let t = py * y as f64;
                let (cy, sy) = (t.cos(), t.sin());
                let row = &mut acc[y * w..(y + 1) * w];
                for x in 0..w {
                    row[x] += cx[x] * cy - sx[x] * sy;
                }
            }
        }
        let norm = 1.0 / (self.wx.len() as f64).sqrt();
        Image::new(
            w,
            h,
            acc.iter()
                .map(|s| (127.5 + 40.0 * s * norm) as f32)
                .collect(),
        )
        .unwrap()
    }
}

/// A motion `M(p) = c + L·(p − c) + d` of frame 1 onto frame 2.
#[derive(Clone, Copy, Debug)]
pub struct Motion {
    /// Linear part `L`.
    pub linear: [[f64; 2]; 2],
    /// Translation `d` in pixels (x right, y down).
    pub shift: [f64; 2],
    /// Centre `c`.
    pub centre: [f64; 2],
}

impl Motion {
    /// A translation by `(dx, dy)` px.
    pub fn translation(dx: f64, dy: f64) -> Self {
        Motion {
            linear: [[1.0, 0.0], [0.0, 1.0]],
            shift: [dx, dy],
            centre: [0.0, 0.0],
        }
    }

    /// A rotation by `angle` radians about the centre of a `size` frame.
    pub fn rotation(angle: f64, size: (usize, usize)) -> Self {
        let (s, c) = angle.sin_cos();
        Motion {
            linear: [[c, -s], [s, c]],
            shift: [0.0, 0.0],
            centre: centre(size),
        }
    }

    /// A uniform scaling by `factor` about the centre of a `size` frame.
    pub fn expansion(factor: f64, size: (usize, usize)) -> Self {
        Motion {
            linear: [[factor, 0.0], [0.0, factor]],
            shift: [0.0, 0.0],
            centre: centre(size),
        }
    }

    /// The same motion backwards (frame 2 onto frame 1).
    pub fn inverse(&self) -> Self {
        let l = inv2(self.linear);
        // M⁻¹(q) = c + L⁻¹(q − c − d) = c + L⁻¹(q − c) − L⁻¹d.
        let d = mul(l, self.shift);
        Motion {
            linear: l,
            shift: [-d[0], -d[1]],
            centre: self.centre,
        }
    }

    /// The ground-truth flow `M(p) − p` at every pixel.
    pub fn flow(&self, (w, h): (usize, usize)) -> Flow {
        Flow::from_fn(w, h, |x, y| {
            let q = self.apply([x as f64, y as f64]);
            ((q[0] - x as f64) as f32, (q[1] - y as f64) as f32)
        })
    }

    fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let r = mul(self.linear, [p[0] - self.centre[0], p[1] - self.centre[1]]);
        [
            self.centre[0] + r[0] + self.shift[0],
            self.centre[1] + r[1] + self.shift[1],
        ]
    }
}

fn centre((w, h): (usize, usize)) -> [f64; 2] {
    [(w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0]
}

fn mul(a: [[f64; 2]; 2], p: [f64; 2]) -> [f64; 2] {
    [
        a[0][0] * p[0] + a[0][1] * p[1],
        a[1][0] * p[0] + a[1][1] * p[1],
    ]
}

fn inv2(a: [[f64; 2]; 2]) -> [[f64; 2]; 2] {
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    [
        [a[1][1] / det, -a[0][1] / det],
        [-a[1][0] / det, a[0][0] / det],
    ]
}

/// A frame pair `(first, second)` with `first(p) = T(p)` and `second(M(p)) = first(p)`,
/// plus the ground-truth flow on the grid of `first`.
pub fn pair(texture: &Texture, motion: Motion, size: (usize, usize)) -> (Image, Image, Flow) {
    let id = [[1.0, 0.0], [0.0, 1.0]];
    let first = texture.render(size, id, [0.0, 0.0]);
    // second(q) = T(M⁻¹(q)) with M⁻¹(q) = A q + b.
    let inv = motion.inverse();
    let a = inv.linear;
    let lc = mul(a, inv.centre);
    let b = [
        inv.centre[0] - lc[0] + inv.shift[0],
        inv.centre[1] - lc[1] + inv.shift[1],
    ];
    let second = texture.render(size, a, b);
    (first, second, motion.flow(size))
}

/// The default test texture: correlation length 2.5 px, 300 components.
pub fn default_texture() -> Texture {
    Texture::smoothed_noise(4, 2.5, 300)
}
