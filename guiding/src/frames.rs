//! A frame's guiding input from the stages before it: the SfS heights of the frame and its
//! neighbours in time, and the optical flow's horizontal velocity (paper §5.2: the SfS +
//! optical flow hybrid gives each target a 3D velocity).

use crate::run::SurfaceFrame;
use crate::targets::vertical_velocity;
use crate::velocity::{VelocitySource, WaveVelocity, choose_velocity_source, height_rate};
use crate::{Grid2, GuidingError};
use sph_core::Real;
use std::collections::VecDeque;

/// Frames [`SurfaceStream`] holds before it decides what [`VelocitySource::Auto`] stands for
/// (the dispersion misfit is pooled over them; fewer only when the sequence is shorter).
pub const AUTO_FRAMES: usize = 16;

/// One frame's [`SurfaceFrame`]: its heights, the horizontal velocity `(u, v)` (domain units
/// per second, y up) and the vertical velocity `w` of [`vertical_velocity`] from the previous
/// and next frames' heights, `frame_dt` apart (one-sided at the ends of the sequence). A
/// sequence of one frame (no neighbour) gets `w = 0`.
pub fn surface_frame(
    previous: Option<&Grid2>,
    height: &Grid2,
    next: Option<&Grid2>,
    u: Grid2,
    v: Grid2,
    frame_dt: Real,
) -> Result<SurfaceFrame, GuidingError> {
    let w = if previous.is_none() && next.is_none() {
        Grid2::constant(height.cols, height.rows, height.dx, 0.0)
    } else {
        vertical_velocity(
            previous.unwrap_or(height),
            height,
            next.unwrap_or(height),
            &u,
            &v,
            if previous.is_some() { frame_dt } else { 0.0 },
            if next.is_some() { frame_dt } else { 0.0 },
        )?
    };
    Ok(SurfaceFrame {
        height: height.clone(),
        u,
        v,
        w,
    })
}

/// Which velocity pair of a sequence frame `k` of `n` takes: the flow from frame `k` to
/// `k + 1`, and the last frame keeps the previous pair's (`None` for a single frame).
pub fn velocity_pair_of(k: usize, n: usize) -> Option<usize> {
    (n > 1).then(|| k.min(n - 2))
}

/// Every frame's [`SurfaceFrame`] of a sequence, by [`SurfaceStream`]: `heights[k]`, and the
/// velocity that `source` stands for (the flow of pair [`velocity_pair_of`]`(k, n)` from
/// `pair_velocities`, `n − 1` pairs of `(u, v)` grids, the flow from frame `k` to `k + 1`; or
/// the mass-conserving velocity of the height change over water `depth` deep). A single frame
/// gets zero velocity.
///
/// # Errors
/// [`GuidingError::InvalidGrid`] when the pair count is not `n − 1` or grids differ in size.
pub fn surface_frames(
    heights: &[Grid2],
    pair_velocities: &[(Grid2, Grid2)],
    frame_dt: Real,
    source: VelocitySource,
    depth: Real,
) -> Result<Vec<SurfaceFrame>, GuidingError> {
    let n = heights.len();
    if pair_velocities.len() != n.saturating_sub(1) {
        return Err(GuidingError::InvalidGrid(format!(
            "{} velocity pairs for {n} frames (need {})",
            pair_velocities.len(),
            n.saturating_sub(1)
        )));
    }
    let mut stream = SurfaceStream::new(source, depth, frame_dt)?;
    let mut frames = Vec::with_capacity(n);
    for (k, h) in heights.iter().enumerate() {
        let flow = k.checked_sub(1).map(|p| pair_velocities[p].clone());
        stream.push(h.clone(), flow)?;
        while let Some(f) = stream.next_frame()? {
            frames.push(f);
        }
    }
    stream.finish();
    while let Some(f) = stream.next_frame()? {
        frames.push(f);
    }
    Ok(frames)
}

/// A frame [`SurfaceStream`] holds until its successor is known.
#[derive(Debug, Clone)]
struct Pending {
    height: Grid2,
    /// The flow from this frame to the next (known when the next arrives).
    velocity: Option<(Grid2, Grid2)>,
}

/// The guiding input of a video, streamed: each frame's heights and the flow from the frame
/// before it in, each frame's [`SurfaceFrame`] out once its successor is known (one frame
/// behind; [`SurfaceStream::finish`] releases the last). It carries the velocity rule of
/// `fluidrec reconstruct`:
/// - the source [`VelocitySource::Auto`] stands for is decided once, on the first
///   [`AUTO_FRAMES`] frames (fewer when the sequence is shorter), by
///   [`choose_velocity_source`];
/// - `Flow`: each frame takes the flow to its successor, the last frame the previous pair's,
///   a single frame none;
/// - `MassConserving`: the linear-wave velocity of the height change ([`WaveVelocity`]);
/// - `w` from the neighbours' heights ([`surface_frame`]).
///
/// ```
/// use guiding::{Grid2, SurfaceStream, VelocitySource};
/// let (cols, rows, dx, dt) = (8, 6, 0.05, 0.04);
/// let mut stream = SurfaceStream::new(VelocitySource::Auto, 0.1, dt)?;
/// let zero = Grid2::constant(cols, rows, dx, 0.0);
/// let mut out = Vec::new();
/// for k in 0..3 {
///     let height = Grid2::constant(cols, rows, dx, 0.1 + 0.001 * k as f32);
///     let flow = (k > 0).then(|| (zero.clone(), zero.clone()));
///     stream.push(height, flow)?;
///     while let Some(frame) = stream.next_frame()? {
///         out.push(frame);
///     }
/// }
/// stream.finish();
/// while let Some(frame) = stream.next_frame()? {
///     out.push(frame);
/// }
/// assert_eq!(out.len(), 3);
/// // A uniform rise has no dispersion to test: `auto` falls back to the flow.
/// assert_eq!(stream.velocity_choice().map(|c| c.0), Some(VelocitySource::Flow));
/// # Ok::<(), guiding::GuidingError>(())
/// ```
#[derive(Debug, Clone)]
pub struct SurfaceStream {
    requested: VelocitySource,
    depth: Real,
    frame_dt: Real,
    pending: VecDeque<Pending>,
    /// The height of the frame before the first pending one (for its `w`).
    previous: Option<Grid2>,
    /// That frame's flow velocity (the last frame keeps it).
    previous_velocity: Option<(Grid2, Grid2)>,
    wave: Option<WaveVelocity>,
    choice: Option<(VelocitySource, Option<f64>)>,
    finished: bool,
}

impl SurfaceStream {
    /// A stream of frames `frame_dt` apart (s) over water `depth` deep (m), with the velocity
    /// `requested`.
    pub fn new(
        requested: VelocitySource,
        depth: Real,
        frame_dt: Real,
    ) -> Result<Self, GuidingError> {
        for (name, v) in [("depth", depth), ("frame_dt", frame_dt)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(GuidingError::InvalidParameter {
                    name,
                    reason: format!("{v} must be > 0"),
                });
            }
        }
        Ok(Self {
            requested,
            depth,
            frame_dt,
            pending: VecDeque::new(),
            previous: None,
            previous_velocity: None,
            wave: None,
            choice: None,
            finished: false,
        })
    }

    /// Add the next frame: its heights and the flow `(u, v)` from the frame pushed before it
    /// (`None` for the first frame, ignored then).
    ///
    /// # Errors
    /// [`GuidingError::InvalidGrid`] after [`SurfaceStream::finish`], or when a frame after
    /// the first comes without its flow.
    pub fn push(
        &mut self,
        height: Grid2,
        flow_from_previous: Option<(Grid2, Grid2)>,
    ) -> Result<(), GuidingError> {
        if self.finished {
            return Err(GuidingError::InvalidGrid(
                "a frame pushed after the stream was finished".into(),
            ));
        }
        // Until `finish`, at least one frame stays pending (next_frame hands out a frame only
        // when its successor is known), so the frame before this one is `pending.back()`.
        match (self.pending.back_mut(), flow_from_previous) {
            (Some(last), Some(flow)) => last.velocity = Some(flow),
            (Some(_), None) => {
                return Err(GuidingError::InvalidGrid(
                    "every frame after the first needs the flow from the frame before it".into(),
                ));
            }
            (None, _) => {}
        }
        self.pending.push_back(Pending {
            height,
            velocity: None,
        });
        Ok(())
    }

    /// The heights of the frames pushed and not yet handed out, in order.
    pub fn pending_heights(&self) -> impl Iterator<Item = &Grid2> {
        self.pending.iter().map(|p| &p.height)
    }

    /// No more frames: the last ones can be handed out.
    pub fn finish(&mut self) {
        self.finished = true;
    }

    /// The source the requested velocity stands for, and the dispersion misfit `Auto` chose
    /// it by; `None` until the first frame is handed out.
    pub fn velocity_choice(&self) -> Option<(VelocitySource, Option<f64>)> {
        self.choice
    }

    /// The surface frames of a whole sequence of inputs, each frame's heights and the flow
    /// from the frame before it (`None` for the first), as an iterator: it pushes inputs as
    /// [`SurfaceStream::next_frame`] needs them, finishes the stream when they end, and
    /// stops at the first error (an input's own, or the stream's as `E`).
    ///
    /// ```
    /// use guiding::{Grid2, SurfaceStream, VelocitySource};
    /// let (cols, rows, dx) = (8, 6, 0.05);
    /// let zero = Grid2::constant(cols, rows, dx, 0.0);
    /// let inputs = (0..5).map(|k| {
    ///     let height = Grid2::constant(cols, rows, dx, 0.1 + 0.001 * k as f32);
    ///     Ok::<_, guiding::GuidingError>((height, (k > 0).then(|| (zero.clone(), zero.clone()))))
    /// });
    /// let stream = SurfaceStream::new(VelocitySource::Auto, 0.1, 0.04)?;
    /// let frames: Vec<_> = stream.frames_of(inputs).collect::<Result<_, _>>()?;
    /// assert_eq!(frames.len(), 5);
    /// # Ok::<(), guiding::GuidingError>(())
    /// ```
    pub fn frames_of<I, E>(self, inputs: I) -> SurfaceFrames<I::IntoIter>
    where
        I: IntoIterator<Item = Result<(Grid2, Option<(Grid2, Grid2)>), E>>,
        E: From<GuidingError>,
    {
        SurfaceFrames {
            stream: self,
            inputs: inputs.into_iter(),
            failed: false,
        }
    }

    /// The next frame's [`SurfaceFrame`], or `None` when it needs more frames (its successor,
    /// or the [`AUTO_FRAMES`] that `Auto` is decided on) or the stream is done.
    pub fn next_frame(&mut self) -> Result<Option<SurfaceFrame>, GuidingError> {
        let ready = if self.choice.is_none() && !self.finished {
            self.pending.len() >= AUTO_FRAMES.max(2)
        } else {
            self.pending.len() >= 2 || (self.finished && !self.pending.is_empty())
        };
        if !ready {
            return Ok(None);
        }
        let (source, _) = *match &mut self.choice {
            Some(choice) => choice,
            empty => {
                let heights: Vec<&Grid2> = self
                    .pending
                    .iter()
                    .take(AUTO_FRAMES)
                    .map(|p| &p.height)
                    .collect();
                empty.insert(choose_velocity_source(
                    self.requested,
                    &heights,
                    self.frame_dt,
                    self.depth,
                )?)
            }
        };
        let Some(current) = self.pending.pop_front() else {
            return Ok(None);
        };
        let next = self.pending.front().map(|p| &p.height);
        let h = &current.height;
        // The last frame keeps the previous pair's velocity; a single frame has none.
        let (u, v) = match (&current.velocity, &self.previous_velocity) {
            (Some(vel), _) | (None, Some(vel)) => vel.clone(),
            (None, None) => {
                let zero = Grid2::constant(h.cols, h.rows, h.dx, 0.0);
                (zero.clone(), zero)
            }
        };
        // A single frame has no height change and keeps its zero velocity.
        let moving = self.previous.is_some() || next.is_some();
        let (u, v) = match source {
            VelocitySource::MassConserving if moving => {
                let dt = self.frame_dt;
                let rate = height_rate(
                    self.previous.as_ref().unwrap_or(h),
                    h,
                    next.unwrap_or(h),
                    if self.previous.is_some() { dt } else { 0.0 },
                    if next.is_some() { dt } else { 0.0 },
                )?;
                let wave = match &mut self.wave {
                    Some(w) => w,
                    empty => empty.insert(WaveVelocity::new(h.cols, h.rows, h.dx, self.depth)?),
                };
                wave.surface_velocity(&rate)?
            }
            _ => (u, v),
        };
        let frame = surface_frame(self.previous.as_ref(), h, next, u, v, self.frame_dt)?;
        self.previous = Some(current.height);
        self.previous_velocity = current.velocity;
        Ok(Some(frame))
    }
}

/// The iterator of [`SurfaceStream::frames_of`].
#[derive(Debug)]
pub struct SurfaceFrames<I> {
    stream: SurfaceStream,
    inputs: I,
    failed: bool,
}

impl<I> SurfaceFrames<I> {
    /// The stream (e.g. its [`SurfaceStream::velocity_choice`]).
    pub fn stream(&self) -> &SurfaceStream {
        &self.stream
    }
}

impl<I, E> Iterator for SurfaceFrames<I>
where
    I: Iterator<Item = Result<(Grid2, Option<(Grid2, Grid2)>), E>>,
    E: From<GuidingError>,
{
    type Item = Result<SurfaceFrame, E>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        loop {
            let step = match self.stream.next_frame() {
                Ok(Some(frame)) => return Some(Ok(frame)),
                Ok(None) if self.stream.finished => return None,
                Ok(None) => match self.inputs.next() {
                    Some(Ok((height, flow))) => self.stream.push(height, flow).map_err(E::from),
                    Some(Err(e)) => Err(e),
                    None => {
                        self.stream.finish();
                        Ok(())
                    }
                },
                Err(e) => Err(E::from(e)),
            };
            if let Err(e) = step {
                self.failed = true;
                return Some(Err(e));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rising_surface_has_its_rate_as_w_and_a_single_frame_none() {
        let (cols, rows, dx, dt) = (6, 4, 0.1, 0.04);
        let h: Vec<Grid2> = (0..3)
            .map(|k| Grid2::constant(cols, rows, dx, 0.1 + 0.002 * k as Real))
            .collect();
        let zero = Grid2::constant(cols, rows, dx, 0.0);
        let pairs = vec![(zero.clone(), zero.clone()); 2];
        let frames = surface_frames(&h, &pairs, dt, VelocitySource::Flow, 0.1).unwrap();
        assert_eq!(frames.len(), 3);
        for f in &frames {
            assert!(
                f.w.data.iter().all(|&w| (w - 0.05).abs() < 1e-4),
                "{:?}",
                f.w.data
            );
        }
        let one = surface_frames(&h[..1], &[], dt, VelocitySource::Flow, 0.1).unwrap();
        assert!(one[0].w.data.iter().all(|&w| w == 0.0));
        assert!(surface_frames(&h, &pairs[..1], dt, VelocitySource::Flow, 0.1).is_err());
    }

    fn grid(cols: usize, rows: usize, seed: u64) -> Grid2 {
        let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let data = (0..cols * rows)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 40) as Real / (1u64 << 24) as Real * 0.01
            })
            .collect();
        Grid2::new(cols, rows, 0.05, data).unwrap()
    }

    proptest::proptest! {
        /// Streamed with `Flow`, whenever the frames are asked for, every frame is the
        /// definition: its heights, the flow of pair `velocity_pair_of(k, n)` (zero for a
        /// single frame) and `w` from its neighbours.
        #[test]
        fn the_stream_gives_each_frame_its_definition(
            n in 1usize..24,
            seed in proptest::prelude::any::<u64>(),
            pulls in proptest::collection::vec(proptest::prelude::any::<bool>(), 24),
        ) {
            let (cols, rows, dt) = (5, 4, 0.04);
            let heights: Vec<Grid2> = (0..n)
                .map(|k| {
                    let mut h = grid(cols, rows, seed ^ k as u64);
                    h.data.iter_mut().for_each(|z| *z += 0.1);
                    h
                })
                .collect();
            let pairs: Vec<(Grid2, Grid2)> = (1..n)
                .map(|k| (grid(cols, rows, seed ^ (100 + k) as u64), grid(cols, rows, seed ^ (200 + k) as u64)))
                .collect();
            let mut stream = SurfaceStream::new(VelocitySource::Flow, 0.1, dt).unwrap();
            let mut out = Vec::new();
            for k in 0..n {
                stream.push(heights[k].clone(), k.checked_sub(1).map(|p| pairs[p].clone())).unwrap();
                if pulls[k] {
                    while let Some(f) = stream.next_frame().unwrap() {
                        out.push(f);
                    }
                }
            }
            stream.finish();
            while let Some(f) = stream.next_frame().unwrap() {
                out.push(f);
            }
            proptest::prop_assert_eq!(out.len(), n);
            let zero = Grid2::constant(cols, rows, 0.05, 0.0);
            for (k, f) in out.iter().enumerate() {
                let (u, v) = match velocity_pair_of(k, n) {
                    Some(p) => pairs[p].clone(),
                    None => (zero.clone(), zero.clone()),
                };
                let want = surface_frame(
                    k.checked_sub(1).map(|p| &heights[p]),
                    &heights[k],
                    heights.get(k + 1),
                    u,
                    v,
                    dt,
                )
                .unwrap();
                proptest::prop_assert_eq!(&f.height.data, &want.height.data);
                proptest::prop_assert_eq!(&f.u.data, &want.u.data);
                proptest::prop_assert_eq!(&f.v.data, &want.v.data);
                proptest::prop_assert_eq!(&f.w.data, &want.w.data);
            }
            proptest::prop_assert!(stream.push(heights[0].clone(), None).is_err());
            // The iterator over the same inputs gives the same frames.
            let inputs = (0..n).map(|k| {
                Ok::<_, GuidingError>((heights[k].clone(), k.checked_sub(1).map(|p| pairs[p].clone())))
            });
            let stream = SurfaceStream::new(VelocitySource::Flow, 0.1, dt).unwrap();
            let iterated: Vec<SurfaceFrame> = stream.frames_of(inputs).collect::<Result<_, _>>().unwrap();
            proptest::prop_assert_eq!(iterated.len(), n);
            for (a, b) in iterated.iter().zip(&out) {
                proptest::prop_assert_eq!(&a.height, &b.height);
                proptest::prop_assert_eq!(&a.u, &b.u);
                proptest::prop_assert_eq!(&a.v, &b.v);
                proptest::prop_assert_eq!(&a.w, &b.w);
            }
        }
    }

    /// The iterator hands out the frames before an input's error, then that error, then
    /// nothing; a stream error (a frame without its flow) comes out the same way.
    #[test]
    fn the_iterator_stops_at_the_first_error() {
        let (cols, rows, dx) = (5, 4, 0.05);
        let zero = || {
            Some((
                Grid2::constant(cols, rows, dx, 0.0),
                Grid2::constant(cols, rows, dx, 0.0),
            ))
        };
        let height = |k: usize| Grid2::constant(cols, rows, dx, 0.1 + 0.001 * k as Real);
        let inputs = (0..30).map(|k| match k {
            20 => Err("frame 20 is unreadable".to_string()),
            _ => Ok((height(k), if k > 0 { zero() } else { None })),
        });
        #[derive(Debug)]
        struct E(String);
        impl From<GuidingError> for E {
            fn from(e: GuidingError) -> Self {
                E(e.to_string())
            }
        }
        let stream = SurfaceStream::new(VelocitySource::Flow, 0.1, 0.04).unwrap();
        let out: Vec<Result<SurfaceFrame, E>> =
            stream.frames_of(inputs.map(|r| r.map_err(E))).collect();
        // The first AUTO_FRAMES decide the velocity; then each frame waits for its
        // successor: frames 0..19 come out, frame 19 waits for frame 20, which fails.
        assert_eq!(out.len(), 20);
        assert!(out[..19].iter().all(Result::is_ok));
        assert!(matches!(&out[19], Err(E(m)) if m.contains("unreadable")));
        let inputs = (0..30).map(|k| {
            Ok::<_, GuidingError>((height(k), if k == 0 || k == 20 { None } else { zero() }))
        });
        let stream = SurfaceStream::new(VelocitySource::Flow, 0.1, 0.04).unwrap();
        let out: Vec<_> = stream.frames_of(inputs).collect();
        assert_eq!(out.len(), 20);
        assert!(out[..19].iter().all(Result::is_ok));
        assert!(matches!(out[19], Err(GuidingError::InvalidGrid(_))));
    }

    #[test]
    fn linear_waves_are_given_their_mass_conserving_velocity() {
        // A standing wave of 0.2 m over 0.1 m of water at its own frequency: `auto` takes the
        // mass-conserving velocity, the time derivative of the heights through WaveVelocity.
        let (cols, rows, dx, depth, dt) = (32, 8, 0.025, 0.1, 0.04);
        let k = std::f64::consts::TAU / 0.4;
        let omega = crate::dispersion_omega(k, depth as f64);
        let heights: Vec<Grid2> = (0..20)
            .map(|f| {
                let t = f as f64 * dt as f64;
                Grid2::from_fn(cols, rows, dx, |x, _| {
                    depth + (0.004 * (k * x as f64).cos() * (omega * t).cos()) as Real
                })
            })
            .collect();
        let zero = Grid2::constant(cols, rows, dx, 0.0);
        let pairs = vec![(zero.clone(), zero); heights.len() - 1];
        let frames = surface_frames(&heights, &pairs, dt, VelocitySource::Auto, depth).unwrap();
        let wave = WaveVelocity::new(cols, rows, dx, depth).unwrap();
        for k in [0, 7, 19] {
            let rate = height_rate(
                &heights[k.max(1) - 1],
                &heights[k],
                &heights[(k + 1).min(19)],
                if k > 0 { dt } else { 0.0 },
                if k < 19 { dt } else { 0.0 },
            )
            .unwrap();
            let (u, v) = wave.surface_velocity(&rate).unwrap();
            assert_eq!(frames[k].u.data, u.data, "frame {k}");
            assert_eq!(frames[k].v.data, v.data, "frame {k}");
            assert!(
                u.data.iter().any(|&x| x.abs() > 1e-4),
                "frame {k}: no orbital velocity"
            );
        }
        let flow = surface_frames(&heights, &pairs, dt, VelocitySource::Flow, depth).unwrap();
        assert!(flow[7].u.data.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn the_last_frame_keeps_the_previous_pair() {
        assert_eq!(velocity_pair_of(0, 1), None);
        assert_eq!(velocity_pair_of(0, 3), Some(0));
        assert_eq!(velocity_pair_of(2, 3), Some(1));
    }
}
