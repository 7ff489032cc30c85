//! Feature selection (paper §6.1): a software off-screen id buffer of the surface layer seen
//! from the top, read by a click with a radius; selection by polygon and by height range.

use crate::{EditError, TargetParticles, check_frame, check_spacing, surface_indices};
use serde::{Deserialize, Serialize};
use sph_core::Real;

/// The id of an empty pixel of an [`IdBuffer`] (and therefore not a valid particle id there).
pub const NO_ID: u32 = u32::MAX;

/// The largest id buffer [`View::new`] accepts, in pixels (256 MiB of ids and depths).
const MAX_PIXELS: usize = 1 << 25;

/// An orthographic top view: a rectangle of the x–y plane cut into square pixels.
///
/// Pixel `(col, row)` is centred at `x = x₀ + (col + ½) p`, `y = y₀ + (rows − row − ½) p`
/// (row 0 at the top, y up, as the frames' pixel convention in `ARCHITECTURE.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct View {
    /// Lower-left corner `(x₀, y₀)` of the viewed rectangle, domain units.
    pub origin: [Real; 2],
    /// Pixels across (x).
    pub cols: usize,
    /// Pixels down (y).
    pub rows: usize,
    /// Pixel size `p`, domain units.
    pub pixel: Real,
}

impl View {
    /// A view from its fields, checked: at least one pixel, at most 2²⁵, finite origin,
    /// pixel size > 0.
    pub fn new(
        origin: [Real; 2],
        cols: usize,
        rows: usize,
        pixel: Real,
    ) -> Result<Self, EditError> {
        if !(pixel.is_finite() && pixel > 0.0) {
            return Err(EditError::InvalidParameter {
                name: "pixel",
                reason: format!("pixel size must be > 0 (got {pixel})"),
            });
        }
        if !origin.iter().all(|c| c.is_finite()) {
            return Err(EditError::InvalidParameter {
                name: "origin",
                reason: format!("view origin {origin:?} is not finite"),
            });
        }
        if cols == 0 || rows == 0 || cols.saturating_mul(rows) > MAX_PIXELS {
            return Err(EditError::InvalidParameter {
                name: "pixel",
                reason: format!(
                    "a {cols} × {rows} id buffer is empty or larger than {MAX_PIXELS} pixels; \
                     choose a larger pixel size"
                ),
            });
        }
        Ok(Self {
            origin,
            cols,
            rows,
            pixel,
        })
    }

    /// The view covering the rectangle `min..max` with pixels of size `pixel` (rounded up to
    /// whole pixels).
    pub fn covering(min: [Real; 2], max: [Real; 2], pixel: Real) -> Result<Self, EditError> {
        let span = |a: Real, b: Real| ((b - a) / pixel).ceil().max(1.0);
        let (cols, rows) = (span(min[0], max[0]), span(min[1], max[1]));
        if !(cols.is_finite() && rows.is_finite()) || cols * rows > MAX_PIXELS as Real {
            return Err(EditError::InvalidParameter {
                name: "pixel",
                reason: format!(
                    "covering {min:?}..{max:?} with pixels of {pixel} needs more than \
                     {MAX_PIXELS} pixels"
                ),
            });
        }
        Self::new(min, cols as usize, rows as usize, pixel)
    }

    /// Centre `(x, y)` of pixel `(col, row)`.
    #[inline]
    pub fn centre(&self, col: usize, row: usize) -> (Real, Real) {
        (
            self.origin[0] + (col as Real + 0.5) * self.pixel,
            self.origin[1] + (self.rows as Real - row as Real - 0.5) * self.pixel,
        )
    }

    /// The pixel `(col, row)` holding `(x, y)`, if it is inside the view.
    pub fn pixel_at(&self, x: Real, y: Real) -> Option<(usize, usize)> {
        let c = ((x - self.origin[0]) / self.pixel).floor();
        let r = (self.rows as Real - (y - self.origin[1]) / self.pixel).floor();
        (c >= 0.0 && r >= 0.0 && c < self.cols as Real && r < self.rows as Real)
            .then_some((c as usize, r as usize))
    }

    /// Columns and rows whose pixel centres may lie within `radius` of `(x, y)` (a slightly
    /// generous box; callers test the centres exactly). `None` when the box misses the view.
    fn pixel_box(&self, x: Real, y: Real, radius: Real) -> Option<[usize; 4]> {
        let p = self.pixel;
        let fc_lo = (x - radius - self.origin[0]) / p - 0.5;
        let fc_hi = (x + radius - self.origin[0]) / p - 0.5;
        let fr_lo = self.rows as Real - 0.5 - (y + radius - self.origin[1]) / p;
        let fr_hi = self.rows as Real - 0.5 - (y - radius - self.origin[1]) / p;
        // floor/ceil already give up to a pixel of slack on each side, far more than the
        // rounding of the four bounds.
        let c0 = (fc_lo.floor() as i64).max(0);
        let c1 = (fc_hi.ceil() as i64).min(self.cols as i64 - 1);
        let r0 = (fr_lo.floor() as i64).max(0);
        let r1 = (fr_hi.ceil() as i64).min(self.rows as i64 - 1);
        (c0 <= c1 && r0 <= r1).then_some([c0 as usize, c1 as usize, r0 as usize, r1 as usize])
    }
}

/// The off-screen id buffer: for every pixel of a [`View`], the id of the surface particle
/// nearest to the camera (highest z) whose splat covers the pixel centre, or [`NO_ID`].
///
/// A splat is the disc of radius `radius` around the particle's (x, y); ties in z go to the
/// smaller id, so the buffer does not depend on the particle order.
#[derive(Debug, Clone, PartialEq)]
pub struct IdBuffer {
    view: View,
    radius: Real,
    ids: Vec<u32>,
    depth: Vec<Real>,
}

/// `bounds` (`[x0, y0, x1, y1]`) grown by `by` on every side.
fn grow(bounds: [Real; 4], by: Real) -> [Real; 4] {
    [
        bounds[0] - by,
        bounds[1] - by,
        bounds[2] + by,
        bounds[3] + by,
    ]
}

impl IdBuffer {
    /// The id buffer [`select`] reads a click from: the whole surface layer of `frame`
    /// (spacing `spacing`), every splat inside the view, pixel and splat radius from `params`.
    /// An editor that answers many clicks on one frame renders it once and calls
    /// [`select_click`] on it.
    ///
    /// # Errors
    /// [`EditError::InvalidInput`] when the frame has no surface-layer particle, and the
    /// errors of [`View::covering`] and [`IdBuffer::render`].
    pub fn of_surface(
        frame: &TargetParticles,
        spacing: Real,
        params: &SelectParams,
    ) -> Result<Self, EditError> {
        check_spacing(spacing)?;
        let bounds = surface_bounds(frame).ok_or_else(|| {
            EditError::InvalidInput("the frame has no surface-layer particle".into())
        })?;
        let splat = params.splat_radius * spacing;
        let grown = grow(bounds, splat);
        let view = View::covering(
            [grown[0], grown[1]],
            [grown[2], grown[3]],
            params.pixel * spacing,
        )?;
        Self::render(frame, view, splat)
    }

    /// Rasterise the surface layer (λ = 0; the lower layers sit right beneath it and would be
    /// hidden anyway) of `frame` into `view`, every particle a disc of `radius`.
    ///
    /// The default radius of [`select`] is `d/√2` for spacing `d`: the smallest disc that
    /// leaves no pixel between the sites of a square lattice uncovered, so every pixel over the
    /// fluid carries an id (with `d/2`, the SSFR point size, the corners between four sites
    /// would be holes).
    pub fn render(frame: &TargetParticles, view: View, radius: Real) -> Result<Self, EditError> {
        check_frame(frame, "id buffer")?;
        if !(radius.is_finite() && radius >= 0.0) {
            return Err(EditError::InvalidParameter {
                name: "splat_radius",
                reason: format!("must be ≥ 0 (got {radius})"),
            });
        }
        let n = view.cols * view.rows;
        let mut buffer = Self {
            view,
            radius,
            ids: vec![NO_ID; n],
            depth: vec![Real::NEG_INFINITY; n],
        };
        let r2 = radius * radius;
        for k in surface_indices(frame) {
            let (p, id) = (frame.positions[k], frame.ids[k]);
            if id == NO_ID {
                return Err(EditError::InvalidInput(format!(
                    "id {NO_ID} is reserved for empty pixels (particle {k})"
                )));
            }
            let Some([c0, c1, r0, r1]) = view.pixel_box(p.x, p.y, radius) else {
                continue;
            };
            for row in r0..=r1 {
                for col in c0..=c1 {
                    let (cx, cy) = view.centre(col, row);
                    let (dx, dy) = (cx - p.x, cy - p.y);
                    if dx * dx + dy * dy <= r2 {
                        let o = row * view.cols + col;
                        if nearer(p.z, id, buffer.depth[o], buffer.ids[o]) {
                            buffer.depth[o] = p.z;
                            buffer.ids[o] = id;
                        }
                    }
                }
            }
        }
        Ok(buffer)
    }

    /// The view rendered.
    pub fn view(&self) -> &View {
        &self.view
    }

    /// The splat radius used.
    pub fn radius(&self) -> Real {
        self.radius
    }

    /// The id at pixel `(col, row)`; `None` outside the view or where no splat covers it.
    pub fn id_at(&self, col: usize, row: usize) -> Option<u32> {
        (col < self.view.cols && row < self.view.rows)
            .then(|| self.ids[row * self.view.cols + col])
            .filter(|&id| id != NO_ID)
    }

    /// All pixels' ids, row-major from the top row, [`NO_ID`] where empty.
    pub fn ids(&self) -> &[u32] {
        &self.ids
    }

    /// All pixels' heights (z of the winning particle), `-∞` where empty.
    pub fn depths(&self) -> &[Real] {
        &self.depth
    }
}

/// The depth test: higher z wins, equal z goes to the smaller id.
#[inline]
fn nearer(z: Real, id: u32, best_z: Real, best_id: u32) -> bool {
    z > best_z || (z == best_z && id < best_id)
}

/// The ids a click selects: those in the pixels whose centres lie within `radius` of
/// `(x, y)` (domain units), plus the pixel under `(x, y)` itself, so a click with radius 0
/// picks the one particle drawn there. Sorted, without duplicates; empty when the click hits
/// no splat. A negative or NaN radius counts as 0.
pub fn select_click(buffer: &IdBuffer, x: Real, y: Real, radius: Real) -> Vec<u32> {
    let radius = radius.max(0.0);
    let view = &buffer.view;
    let mut out = Vec::new();
    if let Some((c, r)) = view.pixel_at(x, y) {
        out.push(buffer.ids[r * view.cols + c]);
    }
    if let Some([c0, c1, r0, r1]) = view.pixel_box(x, y, radius) {
        let r2 = radius * radius;
        for row in r0..=r1 {
            for col in c0..=c1 {
                let (cx, cy) = view.centre(col, row);
                let (dx, dy) = (cx - x, cy - y);
                if dx * dx + dy * dy <= r2 {
                    out.push(buffer.ids[row * view.cols + col]);
                }
            }
        }
    }
    out.retain(|&id| id != NO_ID);
    out.sort_unstable();
    out.dedup();
    out
}

/// The ids of the surface particles whose (x, y) lies inside `polygon` (even–odd rule; the
/// vertices in order, either orientation, the last joined to the first). Sorted.
pub fn select_polygon(
    frame: &TargetParticles,
    polygon: &[[Real; 2]],
) -> Result<Vec<u32>, EditError> {
    check_polygon(polygon)?;
    let mut out: Vec<u32> = surface_indices(frame)
        .into_iter()
        .filter(|&k| inside(polygon, frame.positions[k].x, frame.positions[k].y))
        .map(|k| frame.ids[k])
        .collect();
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// The ids of the surface particles with `min ≤ z ≤ max`. Sorted.
pub fn select_height(frame: &TargetParticles, min: Real, max: Real) -> Vec<u32> {
    let mut out: Vec<u32> = surface_indices(frame)
        .into_iter()
        .filter(|&k| (min..=max).contains(&frame.positions[k].z))
        .map(|k| frame.ids[k])
        .collect();
    out.sort_unstable();
    out.dedup();
    out
}

/// The bounding rectangle `[x_min, y_min, x_max, y_max]` of a frame's surface layer, `None`
/// when it has no surface particle.
pub fn surface_bounds(frame: &TargetParticles) -> Option<[Real; 4]> {
    let mut b: Option<[Real; 4]> = None;
    for k in surface_indices(frame) {
        let p = frame.positions[k];
        let r = b.get_or_insert([p.x, p.y, p.x, p.y]);
        *r = [r[0].min(p.x), r[1].min(p.y), r[2].max(p.x), r[3].max(p.y)];
    }
    b
}

fn check_polygon(polygon: &[[Real; 2]]) -> Result<(), EditError> {
    if polygon.len() < 3 {
        return Err(EditError::InvalidParameter {
            name: "polygon",
            reason: format!("needs at least 3 vertices (got {})", polygon.len()),
        });
    }
    if polygon.iter().flatten().any(|c| !c.is_finite()) {
        return Err(EditError::InvalidParameter {
            name: "polygon",
            reason: "a vertex is not finite".into(),
        });
    }
    Ok(())
}

/// Even–odd point-in-polygon test.
fn inside(polygon: &[[Real; 2]], x: Real, y: Real) -> bool {
    let mut odd = false;
    let mut j = polygon.len() - 1;
    for i in 0..polygon.len() {
        let ([xi, yi], [xj, yj]) = (polygon[i], polygon[j]);
        if (yi > y) != (yj > y) && x < xj + (y - yj) / (yi - yj) * (xi - xj) {
            odd = !odd;
        }
        j = i;
    }
    odd
}

/// A set of stable particle ids (sorted, unique). Ids are the surface-layer site ids of the
/// scene, so one selection applies to every frame of a sequence.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(from = "Vec<u32>", into = "Vec<u32>")]
pub struct Selection {
    ids: Vec<u32>,
}

impl From<Vec<u32>> for Selection {
    fn from(mut ids: Vec<u32>) -> Self {
        ids.sort_unstable();
        ids.dedup();
        Self { ids }
    }
}

impl From<Selection> for Vec<u32> {
    fn from(s: Selection) -> Self {
        s.ids
    }
}

impl FromIterator<u32> for Selection {
    fn from_iter<I: IntoIterator<Item = u32>>(iter: I) -> Self {
        Self::from(iter.into_iter().collect::<Vec<_>>())
    }
}

impl Selection {
    /// The ids, sorted.
    pub fn ids(&self) -> &[u32] {
        &self.ids
    }

    /// Number of ids.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// True when no id is selected.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Whether `id` is selected.
    pub fn contains(&self, id: u32) -> bool {
        self.ids.binary_search(&id).is_ok()
    }

    /// Ids in either selection.
    pub fn union(&self, other: &Selection) -> Selection {
        self.ids.iter().chain(&other.ids).copied().collect()
    }

    /// Ids in both selections.
    pub fn intersection(&self, other: &Selection) -> Selection {
        Selection {
            ids: self
                .ids
                .iter()
                .copied()
                .filter(|&id| other.contains(id))
                .collect(),
        }
    }

    /// Ids in `self` but not in `other`.
    pub fn difference(&self, other: &Selection) -> Selection {
        Selection {
            ids: self
                .ids
                .iter()
                .copied()
                .filter(|&id| !other.contains(id))
                .collect(),
        }
    }
}

/// A region of the top view to select, as a user (or a batch file) describes it.
///
/// Serialised with a `kind` tag, e.g. `{ kind = "click", x = 0.5, y = 0.3, radius = 0.1 }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Region {
    /// A click at `(x, y)` with a radius (domain units), read from the id buffer.
    Click {
        /// Click position x.
        x: Real,
        /// Click position y.
        y: Real,
        /// Radius of the selection disc.
        radius: Real,
    },
    /// The surface particles inside a polygon (vertices `[x, y]` in order).
    Polygon {
        /// Vertices.
        points: Vec<[Real; 2]>,
    },
    /// The surface particles with `min ≤ z ≤ max` (absolute heights above the floor).
    Height {
        /// Lowest height.
        min: Real,
        /// Highest height.
        max: Real,
    },
    /// Given ids (those present in the frame's surface layer are kept).
    Ids {
        /// The ids.
        ids: Vec<u32>,
    },
}

/// How [`select`] renders its id buffer. Lengths are fractions of the particle spacing `d`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectParams {
    /// Pixel size of the id buffer, in units of `d`. Default ½ (four pixels per site).
    pub pixel: Real,
    /// Splat radius of every particle, in units of `d`. Default `1/√2` (see
    /// [`IdBuffer::render`]).
    pub splat_radius: Real,
}

impl Default for SelectParams {
    fn default() -> Self {
        Self {
            pixel: 0.5,
            splat_radius: std::f32::consts::FRAC_1_SQRT_2,
        }
    }
}

/// Select a region of one frame's surface layer (spacing `spacing`). A click is read from an
/// id buffer over the whole frame, as the paper's off-screen rendering does.
///
/// # Errors
/// [`EditError::OutsideScene`] when a click or polygon lies wholly outside the surface layer,
/// [`EditError::EmptySelection`] when the region holds no surface particle, and
/// [`EditError::InvalidParameter`] for a bad radius, polygon or height range.
pub fn select(
    frame: &TargetParticles,
    spacing: Real,
    region: &Region,
    params: &SelectParams,
) -> Result<Selection, EditError> {
    check_spacing(spacing)?;
    check_frame(frame, "frame")?;
    let bounds = surface_bounds(frame)
        .ok_or_else(|| EditError::InvalidInput("the frame has no surface-layer particle".into()))?;
    let ids = match region {
        Region::Click { x, y, radius } => {
            let (x, y, radius) = (*x, *y, *radius);
            if !(x.is_finite() && y.is_finite() && radius.is_finite() && radius >= 0.0) {
                return Err(EditError::InvalidParameter {
                    name: "click",
                    reason: format!(
                        "needs a finite position and a radius ≥ 0 (got ({x}, {y}), {radius})"
                    ),
                });
            }
            let grown = grow(bounds, params.splat_radius * spacing);
            let dx = (grown[0] - x).max(x - grown[2]).max(0.0);
            let dy = (grown[1] - y).max(y - grown[3]).max(0.0);
            if dx * dx + dy * dy > radius * radius {
                return Err(EditError::OutsideScene {
                    what: format!("the click at ({x}, {y}) with radius {radius}"),
                    bounds,
                });
            }
            let buffer = IdBuffer::of_surface(frame, spacing, params)?;
            let ids = select_click(&buffer, x, y, radius);
            if ids.is_empty() {
                return Err(EditError::EmptySelection(format!(
                    "the click at ({x}, {y}) with radius {radius} covers no surface particle"
                )));
            }
            ids
        }
        Region::Polygon { points } => {
            check_polygon(points)?;
            let (mut lo, mut hi) = ([Real::INFINITY; 2], [Real::NEG_INFINITY; 2]);
            for p in points {
                lo = [lo[0].min(p[0]), lo[1].min(p[1])];
                hi = [hi[0].max(p[0]), hi[1].max(p[1])];
            }
            if hi[0] < bounds[0] || lo[0] > bounds[2] || hi[1] < bounds[1] || lo[1] > bounds[3] {
                return Err(EditError::OutsideScene {
                    what: format!("the polygon spanning {lo:?}..{hi:?}"),
                    bounds,
                });
            }
            let ids = select_polygon(frame, points)?;
            if ids.is_empty() {
                return Err(EditError::EmptySelection(format!(
                    "the polygon spanning {lo:?}..{hi:?} holds no surface particle"
                )));
            }
            ids
        }
        Region::Height { min, max } => {
            let (min, max) = (*min, *max);
            if min.is_nan() || max.is_nan() || min > max {
                return Err(EditError::InvalidParameter {
                    name: "height",
                    reason: format!("needs min ≤ max (got {min}..{max})"),
                });
            }
            let ids = select_height(frame, min, max);
            if ids.is_empty() {
                let (lo, hi) = surface_indices(frame)
                    .into_iter()
                    .map(|k| frame.positions[k].z)
                    .fold((Real::INFINITY, Real::NEG_INFINITY), |(a, b), z| {
                        (a.min(z), b.max(z))
                    });
                return Err(EditError::EmptySelection(format!(
                    "no surface particle has a height in {min}..{max} (the frame's heights span {lo:.4}..{hi:.4})"
                )));
            }
            ids
        }
        Region::Ids { ids } => {
            let wanted = Selection::from(ids.clone());
            let present: Vec<u32> = surface_indices(frame)
                .into_iter()
                .map(|k| frame.ids[k])
                .filter(|&id| wanted.contains(id))
                .collect();
            if present.is_empty() {
                return Err(EditError::EmptySelection(format!(
                    "none of the {} given ids is a surface particle of the frame",
                    wanted.len()
                )));
            }
            present
        }
    };
    Ok(Selection::from(ids))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::strategies::{cloud, lattice};
    use proptest::prelude::*;

    /// Brute force: for every pixel in the click, the nearest particle covering its centre.
    fn oracle(
        frame: &TargetParticles,
        view: &View,
        splat: Real,
        x: Real,
        y: Real,
        radius: Real,
    ) -> Vec<u32> {
        let radius = radius.max(0.0);
        let mut out = vec![];
        let under = view.pixel_at(x, y);
        for row in 0..view.rows {
            for col in 0..view.cols {
                let (cx, cy) = view.centre(col, row);
                let (dx, dy) = (cx - x, cy - y);
                if !(dx * dx + dy * dy <= radius * radius || under == Some((col, row))) {
                    continue;
                }
                let mut best: Option<(Real, u32)> = None;
                for k in 0..frame.len() {
                    if frame.layers[k] != 0 {
                        continue;
                    }
                    let p = frame.positions[k];
                    let (ex, ey) = (cx - p.x, cy - p.y);
                    if ex * ex + ey * ey <= splat * splat {
                        let id = frame.ids[k];
                        if best.is_none_or(|(bz, bid)| nearer(p.z, id, bz, bid)) {
                            best = Some((p.z, id));
                        }
                    }
                }
                out.extend(best.map(|b| b.1));
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    proptest! {
        #[test]
        fn click_selection_equals_the_brute_force_oracle(
            frame in cloud(60),
            click in (-0.1f32..1.1, -0.1f32..1.1, 0.0f32..0.3),
            splat in 0.0f32..0.12,
            pixel in 0.01f32..0.06,
        ) {
            let view = View::covering([-0.05, -0.05], [1.05, 1.05], pixel).unwrap();
            let buffer = IdBuffer::render(&frame, view, splat).unwrap();
            let got = select_click(&buffer, click.0, click.1, click.2);
            prop_assert_eq!(got, oracle(&frame, &view, splat, click.0, click.1, click.2));
        }
    }

    #[test]
    fn nearest_to_the_camera_wins_and_lower_layers_are_hidden() {
        let mut frame = lattice(3, 3, 0.1, |_, _| 0.5);
        // Particle 4 (the centre) is raised; a deeper copy of everything sits below.
        frame.positions[4].z = 0.7;
        let lower = frame.clone();
        for k in 0..lower.len() {
            frame
                .positions
                .push(lower.positions[k] - sph_core::Vec3::new(0.0, 0.0, 0.2));
            frame.velocities.push(lower.velocities[k]);
            frame.ids.push(lower.ids[k] + 9);
            frame.layers.push(1);
        }
        let view = View::covering([0.0, 0.0], [0.3, 0.3], 0.01).unwrap();
        // Splats large enough to overlap: the raised centre covers its neighbours' inner halves.
        let buffer = IdBuffer::render(&frame, view, 0.12).unwrap();
        let (c, r) = view.pixel_at(0.12, 0.15).unwrap();
        assert_eq!(buffer.id_at(c, r), Some(4));
        assert!(buffer.ids().iter().all(|&id| id < 9));
        assert_eq!(select_click(&buffer, 0.15, 0.15, 0.0), vec![4]);
        assert_eq!(select_click(&buffer, 0.15, 0.15, 0.3).len(), 9);
    }

    #[test]
    fn the_default_splat_leaves_no_hole_over_the_lattice() {
        let d = 0.02;
        let frame = lattice(20, 10, d, |x, y| 0.1 + 0.01 * (x * 30.0).sin() * y);
        let view = View::covering([0.0, 0.0], [20.0 * d, 10.0 * d], d / 2.0).unwrap();
        let buffer = IdBuffer::render(&frame, view, d * std::f32::consts::FRAC_1_SQRT_2).unwrap();
        assert!(buffer.ids().iter().all(|&id| id != NO_ID));
    }

    #[test]
    fn select_reports_empty_and_outside_regions() {
        let d = 0.05;
        let frame = lattice(10, 10, d, |x, _| 0.2 + 0.1 * x);
        let p = SelectParams::default();
        let inside = select(
            &frame,
            d,
            &Region::Click {
                x: 0.25,
                y: 0.25,
                radius: 0.06,
            },
            &p,
        )
        .unwrap();
        assert!(inside.len() >= 4 && inside.len() <= 9, "{inside:?}");
        let err = select(
            &frame,
            d,
            &Region::Click {
                x: 2.0,
                y: 0.25,
                radius: 0.1,
            },
            &p,
        )
        .unwrap_err();
        assert!(matches!(err, EditError::OutsideScene { .. }), "{err}");
        assert!(err.to_string().contains("outside the scene"), "{err}");
        let err = select(&frame, d, &Region::Height { min: 1.0, max: 2.0 }, &p).unwrap_err();
        assert!(matches!(err, EditError::EmptySelection(_)), "{err}");
        let poly = Region::Polygon {
            points: vec![[3.0, 3.0], [4.0, 3.0], [4.0, 4.0]],
        };
        assert!(matches!(
            select(&frame, d, &poly, &p),
            Err(EditError::OutsideScene { .. })
        ));
        let ids = Region::Ids {
            ids: vec![1000, 2000],
        };
        assert!(matches!(
            select(&frame, d, &ids, &p),
            Err(EditError::EmptySelection(_))
        ));
        let bad = Region::Height { min: 2.0, max: 1.0 };
        assert!(matches!(
            select(&frame, d, &bad, &p),
            Err(EditError::InvalidParameter { .. })
        ));
    }

    #[test]
    fn polygon_and_height_select_the_expected_sites() {
        let d = 0.1;
        let frame = lattice(10, 10, d, |x, _| x);
        // The square 0.2..0.5 holds sites i, j ∈ {2, 3, 4}.
        let poly = [[0.2, 0.2], [0.5, 0.2], [0.5, 0.5], [0.2, 0.5]];
        let ids = select_polygon(&frame, &poly).unwrap();
        let want: Vec<u32> = (2..5)
            .flat_map(|j| (2..5).map(move |i| j * 10 + i))
            .collect();
        assert_eq!(ids, want);
        // Heights z = x: 0.3..0.6 picks the columns at x = 0.35, 0.45 and 0.55.
        let h = select_height(&frame, 0.3, 0.6);
        assert_eq!(h.len(), 30);
        assert!(h.iter().all(|id| (3..6).contains(&(id % 10))));
    }

    #[test]
    fn selection_set_operations() {
        let a = Selection::from(vec![5, 1, 3, 3]);
        let b: Selection = [3, 4, 5].into_iter().collect();
        assert_eq!(a.ids(), &[1, 3, 5]);
        assert_eq!(a.union(&b).ids(), &[1, 3, 4, 5]);
        assert_eq!(a.intersection(&b).ids(), &[3, 5]);
        assert_eq!(a.difference(&b).ids(), &[1]);
        assert!(a.contains(3) && !a.contains(4));
    }
}
