//! Colour segmentation: the region of each palette colour in an RGBA frame, its area, sub-pixel
//! centroid and second moments, for all colours in one pass over the pixels.
//!
//! Classification works on chromaticity, not brightness: each pixel's linear RGB is divided by its
//! largest channel and compared with each palette colour treated the same way. White light (sun
//! and ambient) scales a surface's colour without changing that ratio, so the ambient ramp and the
//! shading of a sphere leave the class unchanged. A 32 x 32 x 32 lookup table on the top five bits
//! of each sRGB channel makes classifying a pixel one table read.

use nalgebra::Vector2;

/// The most colours a palette may have.
pub const MAX_COLOURS: usize = 15;

/// A colour to look for, in linear RGB (0..1).
#[derive(Clone, Debug, PartialEq)]
pub struct PaletteColour {
    /// Name, e.g. `green`.
    pub name: String,
    /// Linear RGB of the surface.
    pub rgb: [f64; 3],
}

/// The palette of a robot's markers, in marker order.
pub fn marker_palette(robot: &crate::robot::RobotDescription) -> Vec<PaletteColour> {
    robot
        .markers
        .iter()
        .map(|m| PaletteColour {
            name: m.name.clone(),
            rgb: m.colour.to_array(),
        })
        .collect()
}

/// Settings of the classifier.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentOptions {
    /// Largest per-channel difference of normalised colour still counted as a match.
    pub tolerance: f64,
    /// Darkest largest-channel linear value still classified (darker pixels are background).
    pub min_brightness: f64,
}

impl Default for SegmentOptions {
    fn default() -> Self {
        Self {
            tolerance: 0.22,
            min_brightness: 0.004,
        }
    }
}

/// The region of one colour in a frame.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Blob {
    /// Number of pixels.
    pub area: u64,
    /// Centroid (px); pixel (i, j) has its centre at (i + 0.5, j + 0.5).
    pub centroid: Vector2<f64>,
    /// Central second moments (px^2): (uu, uv, vv), divided by the area.
    pub second_moments: [f64; 3],
    /// Bounding box (min u, min v, max u, max v) in pixel indices.
    pub bounds: [u32; 4],
}

impl Blob {
    /// The radius (px) of the disc of the same area.
    pub fn radius(&self) -> f64 {
        (self.area as f64 / std::f64::consts::PI).sqrt()
    }
}

/// Why a frame could not be segmented.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SegmentError {
    /// The buffer is not `width * height * 4` bytes.
    #[error("frame buffer has {actual} bytes, expected {expected} for {width}x{height} RGBA")]
    WrongSize {
        /// Bytes given.
        actual: usize,
        /// Bytes expected.
        expected: usize,
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
    },
    /// A width or height of 0.
    #[error("a frame of {width}x{height} has no pixels")]
    Empty {
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
    },
}

/// An error unless `rgba` holds `width * height` RGBA8 pixels, at least one.
fn check_size(rgba: &[u8], width: u32, height: u32) -> Result<(), SegmentError> {
    if width == 0 || height == 0 {
        return Err(SegmentError::Empty { width, height });
    }
    let expected = width as usize * height as usize * 4;
    if rgba.len() == expected {
        Ok(())
    } else {
        Err(SegmentError::WrongSize {
            actual: rgba.len(),
            expected,
            width,
            height,
        })
    }
}

/// A classifier for a palette, built once.
#[derive(Clone)]
pub struct Segmenter {
    names: Vec<String>,
    /// Class of each 5-bit sRGB cell: 0 is background, k + 1 is palette colour k.
    lut: Box<[u8; 32 * 32 * 32]>,
}

impl std::fmt::Debug for Segmenter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Segmenter")
            .field("names", &self.names)
            .finish()
    }
}

fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

impl Segmenter {
    /// A classifier for these colours (at most [`MAX_COLOURS`]).
    ///
    /// # Panics
    /// If the palette has more than [`MAX_COLOURS`] colours.
    pub fn new(palette: &[PaletteColour], options: SegmentOptions) -> Self {
        assert!(
            palette.len() <= MAX_COLOURS,
            "at most {MAX_COLOURS} colours"
        );
        let normalised: Vec<[f64; 3]> = palette
            .iter()
            .map(|p| {
                let m = p.rgb.iter().cloned().fold(0.0, f64::max).max(1e-9);
                [p.rgb[0] / m, p.rgb[1] / m, p.rgb[2] / m]
            })
            .collect();
        let mut lut = Box::new([0u8; 32 * 32 * 32]);
        for r in 0..32 {
            for g in 0..32 {
                for b in 0..32 {
                    // The cell's centre, in linear RGB.
                    let lin = [r, g, b].map(|c| srgb_to_linear((c as f64 * 8.0 + 4.0) / 255.0));
                    let m = lin.iter().cloned().fold(0.0, f64::max);
                    if m < options.min_brightness {
                        continue;
                    }
                    let n = lin.map(|c| c / m);
                    let best = normalised
                        .iter()
                        .enumerate()
                        .map(|(k, p)| {
                            let d = (0..3).map(|i| (n[i] - p[i]).abs()).fold(0.0, f64::max);
                            (k, d)
                        })
                        .filter(|&(_, d)| d <= options.tolerance)
                        .min_by(|a, b| a.1.total_cmp(&b.1));
                    if let Some((k, _)) = best {
                        lut[(r << 10) | (g << 5) | b] = k as u8 + 1;
                    }
                }
            }
        }
        Self {
            names: palette.iter().map(|p| p.name.clone()).collect(),
            lut,
        }
    }

    /// The palette's names, in order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The class of one sRGB pixel: `None` for background, else the palette index.
    pub fn classify(&self, r: u8, g: u8, b: u8) -> Option<usize> {
        let k = self.class_at(&[r, g, b, 255]);
        (k > 0).then(|| k as usize - 1)
    }

    /// The table class of one RGBA8 pixel (0 background, k + 1 palette colour k): one read of the
    /// pixel, the table index being the top five bits of r, g and b.
    #[inline(always)]
    fn class_at(&self, px: &[u8]) -> u8 {
        let p = u32::from_le_bytes([px[0], px[1], px[2], px[3]]);
        let index = ((p >> 3) & 0x1f) << 10 | ((p >> 11) & 0x1f) << 5 | ((p >> 19) & 0x1f);
        self.lut[index as usize]
    }

    /// One pass over an RGBA8 frame: the blob of every palette colour (area 0 if absent).
    pub fn segment(&self, rgba: &[u8], width: u32, height: u32) -> Result<Vec<Blob>, SegmentError> {
        check_size(rgba, width, height)?;
        let k = self.names.len();
        // Per class: count, sum u, sum v, sum uu, sum uv, sum vv (pixel indices, exact in u64),
        // and bounds.
        let mut sums = vec![[0u64; 6]; k + 1];
        let mut bounds = vec![[u32::MAX, u32::MAX, 0, 0]; k + 1];
        let w = width as usize;
        for (v, row) in rgba.chunks_exact(w * 4).enumerate() {
            // Row sums first, to keep the inner loop to adds.
            let mut row_sums = [[0u64; 3]; MAX_COLOURS + 1];
            let mut row_min = [u32::MAX; MAX_COLOURS + 1];
            let mut row_max = [0u32; MAX_COLOURS + 1];
            let mut add = |class: usize, u: usize, n: usize| {
                // Pixels u..u + n, all of one class: their count and sums of u and u^2.
                let s = &mut row_sums[class];
                let (first, last) = (u as u64, (u + n - 1) as u64);
                // Sum of i^2 for i in 0..=m.
                let squares_below = |m: u64| m * (m + 1) * (2 * m + 1) / 6;
                s[0] += n as u64;
                s[1] += n as u64 * (first + last) / 2;
                s[2] += squares_below(last) - squares_below(first) + first * first;
                row_min[class] = row_min[class].min(first as u32);
                row_max[class] = row_max[class].max(last as u32);
            };
            let runs = row.chunks_exact(4 * RUN_PX);
            let tail_start = w - runs.remainder().len() / 4;
            for (k, run) in runs.enumerate() {
                let u = k * RUN_PX;
                // Rendered frames are mostly long stretches of one exact colour (sky, ground):
                // a run whose pixels are all equal is classified once. The test is a branch-free
                // fold that the compiler turns into a few vector compares.
                let first = u32::from_le_bytes([run[0], run[1], run[2], run[3]]);
                let differ = run.chunks_exact(4).fold(0u32, |acc, px| {
                    acc | (u32::from_le_bytes([px[0], px[1], px[2], px[3]]) ^ first)
                });
                if differ == 0 {
                    let class = self.class_at(run) as usize;
                    if class != 0 {
                        add(class, u, RUN_PX);
                    }
                    continue;
                }
                for (i, px) in run.chunks_exact(4).enumerate() {
                    let class = self.class_at(px) as usize;
                    if class != 0 {
                        add(class, u + i, 1);
                    }
                }
            }
            // The pixels past the last whole run, one by one (runs of a fixed length keep the
            // compare above vectorised; folding these into a shorter last run halved the speed).
            for (i, px) in row[4 * tail_start..].chunks_exact(4).enumerate() {
                let class = self.class_at(px) as usize;
                if class != 0 {
                    add(class, tail_start + i, 1);
                }
            }
            let vv = v as u64;
            for class in 1..=k {
                let [n, su, suu] = row_sums[class];
                if n == 0 {
                    continue;
                }
                let s = &mut sums[class];
                s[0] += n;
                s[1] += su;
                s[2] += n * vv;
                s[3] += suu;
                s[4] += su * vv;
                s[5] += n * vv * vv;
                let b = &mut bounds[class];
                b[0] = b[0].min(row_min[class]);
                b[1] = b[1].min(v as u32);
                b[2] = b[2].max(row_max[class]);
                b[3] = b[3].max(v as u32);
            }
        }
        Ok((1..=k)
            .map(|class| {
                let [n, su, sv, suu, suv, svv] = sums[class];
                if n == 0 {
                    return Blob::default();
                }
                let nf = n as f64;
                let mu = su as f64 / nf;
                let mv = sv as f64 / nf;
                Blob {
                    area: n,
                    centroid: Vector2::new(mu + 0.5, mv + 0.5),
                    second_moments: [
                        suu as f64 / nf - mu * mu,
                        suv as f64 / nf - mu * mv,
                        svv as f64 / nf - mv * mv,
                    ],
                    bounds: bounds[class],
                }
            })
            .collect())
    }
}

/// One region of a colour: 8-connected pixels, with any others across a one-pixel seam (see
/// [`MERGE_GAP_PX`]). A sphere cut in two by a link in front of it gives two regions; see
/// [`crate::vision::sphere::rim_near`] for gathering its pieces back.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Region {
    /// Area, centroid, moments and bounds of the region alone.
    pub blob: Blob,
    /// Largest distance from the centroid to the centre of one of its pixels (px).
    pub max_radius: f64,
    /// Centres (px) of its pixels on the free rim: those next to background, where the object's
    /// own outline is seen (even where another marker or a dark link borders them as well), but
    /// not at the frame's edge.
    pub rim: Vec<Vector2<f64>>,
    /// Centres (px) of its edge pixels next to exactly one other palette colour (and to nothing
    /// else that is not its own colour), with that colour's index: where it meets another
    /// object. When that object is behind it, this is its own outline too.
    pub against: Vec<(Vector2<f64>, usize)>,
}

/// Pixels per run tested at once for one exact colour in [`Segmenter::segment`].
const RUN_PX: usize = 16;

/// Connected pieces of one colour whose bounding boxes are this close (px) count as one region.
/// Kept small: a wider gap would merge a sphere with an object of the same colour beside it.
pub const MERGE_GAP_PX: u32 = 1;
/// A pixel whose brightest sRGB channel is below this is dark enough to be a (black) link.
pub const DARK_SRGB: u8 = 24;

impl Region {
    /// The farthest pixel centre's distance against the radius of a disc of the same area: about 1
    /// for a disc (0.98 to 1.0 when digitised), 1.05 for an ellipse elongated by 10 % (the
    /// perspective image of a sphere off the optical axis is less), 1.13 to 1.25 for a square of 10
    /// px and more, more still for rectangles and slivers.
    pub fn roundness(&self) -> f64 {
        let equivalent = self.blob.radius();
        self.max_radius / equivalent.max(0.5)
    }
}

impl Segmenter {
    /// The regions of palette colour `colour` inside `blob.bounds` (the colour's blob from
    /// [`Segmenter::segment`] of the same frame), largest first: 8-connected pieces, those close
    /// together merged, each with its free rim. Only the bounding box (and its border) is visited,
    /// so this is cheap next to the full pass.
    pub fn regions(
        &self,
        rgba: &[u8],
        width: u32,
        height: u32,
        colour: usize,
        blob: &Blob,
    ) -> Result<Vec<Region>, SegmentError> {
        check_size(rgba, width, height)?;
        if blob.area == 0 || colour >= self.names.len() {
            return Ok(Vec::new());
        }
        let [u0, v0, u1, v1] = blob.bounds;
        let (u1, v1) = (u1.min(width - 1), v1.min(height - 1));
        if u0 > u1 || v0 > v1 {
            return Ok(Vec::new());
        }
        let (bw, bh) = ((u1 - u0 + 1) as usize, (v1 - v0 + 1) as usize);
        let class = colour as u8 + 1;
        let w = width as usize;
        // 0: not this colour; 1: this colour, unvisited; 2: visited.
        let mut mask: Vec<u8> = (0..bh)
            .flat_map(|y| (0..bw).map(move |x| (x, y)))
            .map(|(x, y)| {
                let i = ((v0 as usize + y) * w + u0 as usize + x) * 4;
                u8::from(self.class_at(&rgba[i..i + 4]) == class)
            })
            .collect();
        // Connected pieces, each a list of (x, y) in the box.
        let mut pieces: Vec<Vec<(usize, usize)>> = Vec::new();
        let mut stack = Vec::new();
        for start in 0..mask.len() {
            if mask[start] != 1 {
                continue;
            }
            mask[start] = 2;
            stack.push(start);
            let mut pixels = Vec::new();
            while let Some(i) = stack.pop() {
                let (x, y) = (i % bw, i / bw);
                pixels.push((x, y));
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                        if nx < 0 || ny < 0 || nx >= bw as i64 || ny >= bh as i64 {
                            continue;
                        }
                        let j = ny as usize * bw + nx as usize;
                        if mask[j] == 1 {
                            mask[j] = 2;
                            stack.push(j);
                        }
                    }
                }
            }
            pieces.push(pixels);
        }
        // Pieces whose boxes are within MERGE_GAP_PX of each other form one region.
        let boxes: Vec<[usize; 4]> = pieces
            .iter()
            .map(|p| {
                p.iter().fold([usize::MAX, usize::MAX, 0, 0], |b, &(x, y)| {
                    [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)]
                })
            })
            .collect();
        let gap = MERGE_GAP_PX as usize;
        let near = |a: &[usize; 4], b: &[usize; 4]| {
            a[0] <= b[2] + gap && b[0] <= a[2] + gap && a[1] <= b[3] + gap && b[1] <= a[3] + gap
        };
        let mut group: Vec<usize> = (0..pieces.len()).collect();
        let root = |group: &mut Vec<usize>, mut i: usize| {
            while group[i] != i {
                group[i] = group[group[i]];
                i = group[i];
            }
            i
        };
        // A sweep along u: only pieces whose u ranges come within the gap can be near (every pair
        // was compared before, which took seconds on a frame of noise: 150 000 pieces).
        let mut order: Vec<usize> = (0..pieces.len()).collect();
        order.sort_by_key(|&i| boxes[i][0]);
        let mut active: Vec<usize> = Vec::new();
        for &a in &order {
            active.retain(|&b| boxes[b][2] + gap >= boxes[a][0]);
            for &b in &active {
                if near(&boxes[a], &boxes[b]) {
                    let (ra, rb) = (root(&mut group, a), root(&mut group, b));
                    group[ra.max(rb)] = ra.min(rb);
                }
            }
            active.push(a);
        }
        let mut members: std::collections::BTreeMap<usize, Vec<(usize, usize)>> =
            std::collections::BTreeMap::new();
        for (i, piece) in pieces.into_iter().enumerate() {
            let r = root(&mut group, i);
            members.entry(r).or_default().extend(piece);
        }
        // The class of a frame pixel, or None outside the frame; and whether it is dark.
        let at = |u: i64, v: i64| -> Option<(u8, bool)> {
            if u < 0 || v < 0 || u >= width as i64 || v >= height as i64 {
                return None;
            }
            let i = (v as usize * w + u as usize) * 4;
            let dark = rgba[i].max(rgba[i + 1]).max(rgba[i + 2]) < DARK_SRGB;
            Some((self.class_at(&rgba[i..i + 4]), dark))
        };
        let mut regions = Vec::new();
        for pixels in members.into_values() {
            let n = pixels.len() as f64;
            let (su, sv) = pixels
                .iter()
                .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x as f64, b + y as f64));
            let (mu, mv) = (su / n, sv / n);
            let mut m = [0.0; 3];
            let mut max_r2: f64 = 0.0;
            let mut bounds = [u32::MAX, u32::MAX, 0, 0];
            let mut rim = Vec::new();
            let mut against = Vec::new();
            for &(x, y) in &pixels {
                let (du, dv) = (x as f64 - mu, y as f64 - mv);
                m[0] += du * du;
                m[1] += du * dv;
                m[2] += dv * dv;
                max_r2 = max_r2.max(du * du + dv * dv);
                let (u, v) = (u0 + x as u32, v0 + y as u32);
                bounds = [
                    bounds[0].min(u),
                    bounds[1].min(v),
                    bounds[2].max(u),
                    bounds[3].max(v),
                ];
                // On the free rim: a 4-neighbour is background (no palette colour, not dark), and
                // none is off the frame. The outline passes between it and that neighbour whatever
                // else borders it: a sliver a pixel wide beside a marker in front is all outline.
                let neighbours = [(-1, 0), (1, 0), (0, -1), (0, 1)]
                    .map(|(dx, dy)| at(u as i64 + dx, v as i64 + dy));
                let free = neighbours.iter().any(|n| matches!(n, Some((0, false))));
                let framed = neighbours.iter().all(Option::is_some);
                let centre = Vector2::new(u as f64 + 0.5, v as f64 + 0.5);
                if free && framed {
                    rim.push(centre);
                } else if framed && !free {
                    // Next to one other colour only (no background, nothing dark)?
                    let mut other = None;
                    let mut single = true;
                    for &(c, dark) in neighbours.iter().flatten() {
                        if c == class {
                            continue;
                        }
                        if c == 0 || dark || other.is_some_and(|o| o != c) {
                            single = false;
                        }
                        other = Some(c);
                    }
                    if let (true, Some(c)) = (single, other) {
                        against.push((centre, c as usize - 1));
                    }
                }
            }
            regions.push(Region {
                blob: Blob {
                    area: pixels.len() as u64,
                    centroid: Vector2::new(u0 as f64 + mu + 0.5, v0 as f64 + mv + 0.5),
                    second_moments: m.map(|x| x / n),
                    bounds,
                },
                max_radius: max_r2.sqrt(),
                rim,
                against,
            });
        }
        regions.sort_by_key(|r| std::cmp::Reverse(r.blob.area));
        Ok(regions)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Xorshift;

    fn palette() -> Vec<PaletteColour> {
        [
            ("green", [0.0, 0.8, 0.0]),
            ("yellow", [0.8, 0.8, 0.0]),
            ("blue", [0.0, 0.0, 0.8]),
            ("red", [0.8, 0.0, 0.0]),
            ("orange", [1.0, 0.5, 0.0]),
        ]
        .into_iter()
        .map(|(n, rgb)| PaletteColour {
            name: n.into(),
            rgb,
        })
        .collect()
    }

    fn linear_to_srgb_u8(c: f64) -> u8 {
        let s = if c <= 0.0031308 {
            c * 12.92
        } else {
            1.055 * c.powf(1.0 / 2.4) - 0.055
        };
        (s * 255.0).round().clamp(0.0, 255.0) as u8
    }

    /// A frame of grey background with filled discs, each shaded by `brightness`.
    fn frame(w: u32, h: u32, discs: &[(f64, f64, f64, [f64; 3], f64)]) -> Vec<u8> {
        let mut data = vec![0u8; (w * h * 4) as usize];
        for y in 0..h {
            for x in 0..w {
                let i = ((y * w + x) * 4) as usize;
                let mut c = [0.3, 0.3, 0.3];
                for &(cx, cy, r, rgb, brightness) in discs {
                    let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
                    if (u - cx).powi(2) + (v - cy).powi(2) <= r * r {
                        c = rgb.map(|k| k * brightness);
                    }
                }
                data[i..i + 4].copy_from_slice(&[
                    linear_to_srgb_u8(c[0]),
                    linear_to_srgb_u8(c[1]),
                    linear_to_srgb_u8(c[2]),
                    255,
                ]);
            }
        }
        data
    }

    #[test]
    fn discs_of_known_centre_at_any_brightness() {
        let s = Segmenter::new(&palette(), SegmentOptions::default());
        for brightness in [0.1, 0.4, 1.0] {
            let discs = [
                (100.3, 80.7, 20.0, [0.0, 0.8, 0.0], brightness),
                (200.0, 150.5, 12.5, [0.8, 0.8, 0.0], brightness),
                (50.5, 200.25, 9.0, [0.0, 0.0, 0.8], brightness),
                (250.0, 40.0, 6.0, [0.8, 0.0, 0.0], brightness),
                (150.0, 250.0, 8.0, [1.0, 0.5, 0.0], brightness),
            ];
            let blobs = s.segment(&frame(300, 300, &discs), 300, 300).unwrap();
            for (blob, d) in blobs.iter().zip(&discs) {
                let area = std::f64::consts::PI * d.2 * d.2;
                assert!(
                    (blob.area as f64 - area).abs() < 0.05 * area + 4.0,
                    "{blob:?} {d:?}"
                );
                assert!(
                    (blob.centroid - Vector2::new(d.0, d.1)).norm() < 0.1,
                    "{blob:?} {d:?}"
                );
                // A disc's second moments: r^2 / 4 on each axis, none across.
                assert!(
                    (blob.second_moments[0] - d.2 * d.2 / 4.0).abs() < 0.1 * d.2 * d.2 / 4.0 + 0.5
                );
                assert!(blob.second_moments[1].abs() < 0.5);
            }
        }
    }

    #[test]
    fn empty_frame_has_no_blobs_and_one_colour_everywhere_is_one_blob() {
        let s = Segmenter::new(&palette(), SegmentOptions::default());
        let blobs = s.segment(&frame(64, 48, &[]), 64, 48).unwrap();
        assert!(blobs.iter().all(|b| b.area == 0));
        let all_red = frame(64, 48, &[(32.0, 24.0, 1000.0, [0.8, 0.0, 0.0], 1.0)]);
        let blobs = s.segment(&all_red, 64, 48).unwrap();
        assert_eq!(blobs[3].area, 64 * 48);
        assert!((blobs[3].centroid - Vector2::new(32.0, 24.0)).norm() < 1e-9);
        assert_eq!(blobs[3].bounds, [0, 0, 63, 47]);
        assert!(blobs.iter().enumerate().all(|(i, b)| i == 3 || b.area == 0));
    }

    /// A frame with an axis-aligned filled square of `colour` (linear RGB) at (x0, y0), side `side`.
    fn add_square(data: &mut [u8], w: u32, x0: u32, y0: u32, side: u32, colour: [f64; 3]) {
        for y in y0..y0 + side {
            for x in x0..x0 + side {
                let i = ((y * w + x) * 4) as usize;
                data[i..i + 3].copy_from_slice(&colour.map(linear_to_srgb_u8));
            }
        }
    }

    #[test]
    fn regions_split_a_colour_and_tell_a_disc_from_a_square() {
        let orange = [1.0, 0.5, 0.0];
        let (w, h) = (120, 80);
        // Discs from the size of the target at 18 m (radius ~6.6 px) up, beside a square.
        for radius in [5.0, 6.6, 9.0, 14.0] {
            let mut data = frame(w, h, &[(30.3, 40.6, radius, orange, 0.6)]);
            add_square(
                &mut data,
                w,
                70,
                30,
                (2.0 * radius) as u32,
                orange.map(|c| c * 0.5),
            );
            let s = Segmenter::new(&palette(), SegmentOptions::default());
            let blobs = s.segment(&data, w, h).unwrap();
            let regions = s.regions(&data, w, h, 4, &blobs[4]).unwrap();
            assert_eq!(regions.len(), 2, "radius {radius}");
            let total: u64 = regions.iter().map(|r| r.blob.area).sum();
            assert_eq!(total, blobs[4].area);
            let disc = regions
                .iter()
                .find(|r| r.blob.centroid.x < 50.0)
                .expect("the disc");
            let square = regions
                .iter()
                .find(|r| r.blob.centroid.x > 50.0)
                .expect("the square");
            // A digital disc's centroid is off its true centre by up to about a pixel over r.
            assert!(
                (disc.blob.centroid - Vector2::new(30.3, 40.6)).norm() < 1.2 / radius,
                "{disc:?}"
            );
            assert!(
                disc.roundness() < 1.03,
                "disc r {radius}: {}",
                disc.roundness()
            );
            assert!(
                square.roundness() > 1.12,
                "square r {radius}: {}",
                square.roundness()
            );
        }
    }

    #[test]
    fn regions_of_an_absent_colour_or_a_wrong_buffer() {
        let s = Segmenter::new(&palette(), SegmentOptions::default());
        let data = frame(20, 10, &[]);
        let blobs = s.segment(&data, 20, 10).unwrap();
        assert!(s.regions(&data, 20, 10, 4, &blobs[4]).unwrap().is_empty());
        assert!(s.regions(&data[..10], 20, 10, 4, &blobs[4]).is_err());
    }

    #[test]
    fn wrong_buffer_size_is_an_error() {
        let s = Segmenter::new(&palette(), SegmentOptions::default());
        let err = s.segment(&[0u8; 100], 10, 10).unwrap_err();
        assert!(err.to_string().contains("expected 400"), "{err}");
        // No pixels at all (found by the fuzzer: a width of 0 divided the rows by 0).
        for (w, h) in [(0, 10), (10, 0), (0, 0)] {
            let err = s.segment(&[], w, h).unwrap_err();
            assert_eq!(
                err,
                SegmentError::Empty {
                    width: w,
                    height: h
                }
            );
            let blob = Blob {
                area: 1,
                ..Blob::default()
            };
            assert!(s.regions(&[], w, h, 0, &blob).is_err());
        }
    }

    #[test]
    fn background_and_sky_are_not_markers() {
        let s = Segmenter::new(&palette(), SegmentOptions::default());
        for (r, g, b) in [
            (158, 184, 217),
            (90, 90, 90),
            (255, 255, 255),
            (0, 0, 0),
            (20, 20, 20),
        ] {
            assert_eq!(s.classify(r, g, b), None, "({r}, {g}, {b})");
        }
    }

    #[test]
    fn marker_at_the_border_and_overlapping_markers() {
        let s = Segmenter::new(&palette(), SegmentOptions::default());
        // A red disc cut by the left border: only its inside half is counted.
        let blobs = s
            .segment(
                &frame(100, 100, &[(0.0, 50.0, 10.0, [0.8, 0.0, 0.0], 1.0)]),
                100,
                100,
            )
            .unwrap();
        let red = blobs[3];
        assert!(
            (red.area as f64 - std::f64::consts::PI * 50.0).abs() < 10.0,
            "{red:?}"
        );
        assert_eq!(red.bounds[0], 0);
        assert!(red.centroid.x > 3.0 && red.centroid.x < 6.0, "{red:?}");
        // Blue drawn over yellow: yellow loses the covered part, blue is whole, nothing merges.
        let discs = [
            (50.0, 50.0, 15.0, [0.8, 0.8, 0.0], 1.0),
            (62.0, 50.0, 8.0, [0.0, 0.0, 0.8], 1.0),
        ];
        let blobs = s.segment(&frame(100, 100, &discs), 100, 100).unwrap();
        let (yellow, blue) = (blobs[1], blobs[2]);
        assert!(
            (blue.area as f64 - std::f64::consts::PI * 64.0).abs() < 8.0,
            "{blue:?}"
        );
        assert!((blue.centroid - Vector2::new(62.0, 50.0)).norm() < 0.1);
        assert!((yellow.area as f64) < std::f64::consts::PI * 225.0 * 0.95);
        assert!(
            yellow.centroid.x < 50.0,
            "the hidden part pulls yellow's centroid away"
        );
        // Where they meet: blue's edge against yellow (colour 1) is blue's own outline; yellow's
        // edge against blue (colour 2) is not yellow's, and is not on its free rim either: every
        // pixel of its free rim lies on yellow's own outline (within the pixel next to it).
        let data = frame(100, 100, &discs);
        let blue_region = &s.regions(&data, 100, 100, 2, &blue).unwrap()[0];
        let yellow_region = &s.regions(&data, 100, 100, 1, &yellow).unwrap()[0];
        assert!(blue_region.against.len() > 10, "{:?}", blue_region.against);
        for (p, k) in &blue_region.against {
            assert_eq!(*k, 1);
            assert!(
                ((p - Vector2::new(62.0, 50.0)).norm() - 8.0).abs() < 1.0,
                "{p}"
            );
            assert!((p - Vector2::new(50.0, 50.0)).norm() < 15.5, "{p}");
        }
        assert!(yellow_region.against.iter().all(|(_, k)| *k == 2));
        assert!(yellow_region.rim.len() > 40, "{:?}", yellow_region.rim);
        for p in &yellow_region.rim {
            let off = (p - Vector2::new(50.0, 50.0)).norm() - 15.0;
            assert!(
                (-1.0..=0.0).contains(&off),
                "{p} lies {off} px off yellow's outline"
            );
        }
        let blue_outline = blue_region.rim.len() + blue_region.against.len();
        assert!(
            blue_outline > 40,
            "whole outline, free or against yellow: {blue_outline}"
        );
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

        #[test]
        fn random_frames_never_panic_or_give_nan(
            w in 1u32..64,
            h in 1u32..64,
            seed in proptest::prelude::any::<u64>(),
        ) {
            let s = Segmenter::new(&palette(), SegmentOptions::default());
            let mut rng = Xorshift::new(seed);
            let data: Vec<u8> = (0..w * h * 4).map(|_| rng.next_u64() as u8).collect();
            let blobs = s.segment(&data, w, h).unwrap();
            for b in blobs {
                proptest::prop_assert!(b.centroid.iter().all(|c| c.is_finite()));
                let [uu, uv, vv] = b.second_moments;
                proptest::prop_assert!(uu.is_finite() && uv.is_finite() && vv.is_finite());
                // Variances are never negative, and the covariance is bounded by them.
                proptest::prop_assert!(uu > -1e-9 && vv > -1e-9);
                proptest::prop_assert!(uv * uv <= uu * vv + 1e-6);
                if b.area > 0 {
                    proptest::prop_assert!(b.centroid.x >= 0.0 && b.centroid.x <= w as f64);
                    proptest::prop_assert!(b.centroid.y >= 0.0 && b.centroid.y <= h as f64);
                }
            }
        }

        #[test]
        fn runs_of_one_colour_give_the_same_blobs_as_pixel_by_pixel(
            w in 1u32..80,
            h in 1u32..12,
            seed in proptest::prelude::any::<u64>(),
        ) {
            // Frames of runs (1 to 40 px) of palette colours, sky and noise, so that both the
            // one-colour runs and the pixel-by-pixel path are taken, at widths that are not
            // multiples of the run length.
            let s = Segmenter::new(&palette(), SegmentOptions::default());
            let colours: Vec<[u8; 4]> = palette()
                .iter()
                .map(|p| {
                    let c = p.rgb.map(|x| linear_to_srgb_u8(x * 0.7));
                    [c[0], c[1], c[2], 255]
                })
                .chain([[158, 184, 217, 255], [136, 136, 136, 255]])
                .collect();
            let mut rng = Xorshift::new(seed);
            let mut next = || rng.next_u64();
            let mut data = Vec::with_capacity((w * h * 4) as usize);
            while data.len() < (w * h * 4) as usize {
                let len = 1 + next() % 40;
                let pick = next() as usize % (colours.len() + 1);
                for _ in 0..len {
                    let px = colours.get(pick).copied().unwrap_or_else(|| {
                        let r = next().to_le_bytes();
                        [r[0], r[1], r[2], 255]
                    });
                    data.extend_from_slice(&px);
                }
            }
            data.truncate((w * h * 4) as usize);
            let blobs = s.segment(&data, w, h).unwrap();
            // Reference: every pixel classified on its own.
            for (k, b) in blobs.iter().enumerate() {
                let mut n = 0u64;
                let (mut su, mut sv, mut suu) = (0.0, 0.0, 0.0);
                let mut bounds = [u32::MAX, u32::MAX, 0, 0];
                for (i, px) in data.chunks_exact(4).enumerate() {
                    if s.classify(px[0], px[1], px[2]) != Some(k) {
                        continue;
                    }
                    let (u, v) = ((i as u32 % w), (i as u32 / w));
                    n += 1;
                    su += u as f64;
                    sv += v as f64;
                    suu += (u as f64).powi(2);
                    bounds = [bounds[0].min(u), bounds[1].min(v), bounds[2].max(u), bounds[3].max(v)];
                }
                proptest::prop_assert_eq!(b.area, n);
                if n > 0 {
                    let nf = n as f64;
                    proptest::prop_assert!((b.centroid.x - (su / nf + 0.5)).abs() < 1e-9);
                    proptest::prop_assert!((b.centroid.y - (sv / nf + 0.5)).abs() < 1e-9);
                    let uu = suu / nf - (su / nf).powi(2);
                    proptest::prop_assert!((b.second_moments[0] - uu).abs() < 1e-6);
                    proptest::prop_assert_eq!(b.bounds, bounds);
                }
            }
        }
    }

    #[test]
    fn a_sliver_beside_a_marker_in_front_is_outline() {
        // Orange (colour 4) behind red, showing only a crescent a pixel wide on its left, as the
        // target does behind the end effector's marker when the arm is almost on it.
        let s = Segmenter::new(&palette(), SegmentOptions::default());
        let (centre, radius) = (Vector2::new(50.0, 50.0), 8.0);
        let discs = [
            (centre.x, centre.y, radius, [1.0, 0.5, 0.0], 1.0),
            (51.5, 50.0, 8.6, [0.8, 0.0, 0.0], 1.0),
        ];
        let data = frame(100, 100, &discs);
        let blobs = s.segment(&data, 100, 100).unwrap();
        let orange = &s.regions(&data, 100, 100, 4, &blobs[4]).unwrap()[0];
        // Every pixel of it is outline: next to background on its left, red on its right.
        assert_eq!(orange.rim.len() as u64, orange.blob.area, "{orange:?}");
        assert!(orange.rim.len() >= 5, "{orange:?}");
        for p in &orange.rim {
            let off = (p - centre).norm() - radius;
            assert!(
                (-1.0..=0.0).contains(&off),
                "{p} lies {off} px off the outline"
            );
        }
    }
}
