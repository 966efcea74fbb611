//! Pictures of baked assets: axis-aligned slices of their fields and maps as RGB images, and
//! the dihedral angle histogram of a tetrahedral mesh (`seam inspect FILE --png DIR`,
//! docs/inspect.md).
//!
//! - hp-SDF ([`hp_sdf_pictures`]): the signed distance on each slice in a diverging colour map
//!   with the zero contour in black, and the polynomial degree and octree depth of the leaf
//!   cell at each pixel (the thesis' Fig. 5.4–5.6) with the cell boundaries in black.
//! - Density map ([`density_pictures`]): ρB (sequential, 0 … ρ0) and Φ (diverging, zero
//!   contour) on each slice, neutral grey outside the kept cells (Fig. 7.3).
//! - Tet mesh ([`tet_pictures`]): the tetrahedra cut by each slice, coloured by their minimum
//!   dihedral angle and by refinement generation, with the cut's edges in black; the histogram
//!   of all dihedral angles.
//!
//! Everything is deterministic: the same asset and options give the same pixels (every pixel is
//! computed from its own position; tetrahedra are drawn in index order) and the same PNG bytes.
//!
//! ```
//! use seam_bake::inspect::{Axis, SliceOptions, tet_pictures};
//! use seam_bake::tet_blocks::box_mesh;
//! use seam_formats::{Container, Manifest, SectionOptions};
//!
//! let tets = box_mesh([2, 1, 1], [2.0, 1.0, 1.0])?;
//! let writer = seam_formats::tet_mesh::writer(
//!     &tets.positions, &tets.tets, None, &Manifest::new("tet-mesh"), SectionOptions::RAW)?;
//! let container = Container::from_bytes(&writer.to_bytes()?)?;
//! let mesh = seam_formats::tet_mesh::TetMesh::new(&container)?;
//! let options = SliceOptions { axis: Axis::Z, slices: 1, resolution: 64 };
//! let pictures = tet_pictures(&mesh, &options);
//! assert_eq!(pictures[0].name, "tets-quality-z-0.png");
//! assert_eq!((pictures[0].image.width(), pictures[0].image.height()), (64, 32));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::io::{self, Write};
use std::path::Path;

use image::ImageEncoder;
use image::codecs::png::PngEncoder;
use nalgebra::Point3;
use rayon::prelude::*;
use seam_formats::Aabb;
use seam_formats::hp_sdf::{HpSdfView, LEAF_BIT, unpack_leaf};
use seam_formats::tet_mesh::{GENERATION_MASK, TetMesh};
use seam_runtime::boundary::DensityMapRef;
use seam_runtime::sdf::HpSdfRef;
use seam_runtime::tet_quality::{REGULAR_DIHEDRAL_DEG, dihedral_angles};

use crate::isosurface_stuffing::{MAX_DIHEDRAL_DEG, MIN_DIHEDRAL_DEG};

/// An sRGB colour.
pub type Rgb = [u8; 3];

/// Pixels outside the asset's data (outside a density map's kept cells, outside a tet mesh).
pub const OUTSIDE: Rgb = [128, 128, 128];
/// Zero contours, cell boundaries and tetrahedron edges.
pub const LINE: Rgb = [0, 0, 0];

/// An RGB image, row after row from the top, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    width: u32,
    height: u32,
    pixels: Vec<u8>,
}

impl Image {
    /// An image of `width × height` pixels of colour `fill`.
    pub fn new(width: u32, height: u32, fill: Rgb) -> Image {
        let n = width as usize * height as usize;
        Image {
            width,
            height,
            pixels: fill.repeat(n),
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The colour at column `x`, row `y` (row 0 at the top); black outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Rgb {
        if x >= self.width || y >= self.height {
            return LINE;
        }
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.pixels[i], self.pixels[i + 1], self.pixels[i + 2]]
    }

    /// Sets the colour at column `x`, row `y`; nothing outside the image.
    pub fn set(&mut self, x: u32, y: u32, c: Rgb) {
        if x < self.width && y < self.height {
            let i = 3 * (y as usize * self.width as usize + x as usize);
            self.pixels[i..i + 3].copy_from_slice(&c);
        }
    }

    /// The raw RGB bytes.
    pub fn rgb(&self) -> &[u8] {
        &self.pixels
    }

    /// The image encoded as PNG (8-bit RGB).
    pub fn to_png(&self) -> io::Result<Vec<u8>> {
        let mut out = Vec::new();
        PngEncoder::new(&mut out)
            .write_image(
                &self.pixels,
                self.width,
                self.height,
                image::ColorType::Rgb8,
            )
            .map_err(io::Error::other)?;
        Ok(out)
    }

    /// Writes the image as a PNG file atomically: a temporary file next to `path`, readable by
    /// all (mode 0644, as assets are), synced, then renamed to `path`.
    pub fn write_png(&self, path: &Path) -> io::Result<()> {
        let bytes = self.to_png()?;
        crate::frames::write_atomic(path, |w| w.write_all(&bytes))
    }
}

/// The axis a slice is perpendicular to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// Slices of constant x; the image shows y to the right and z up.
    X,
    /// Slices of constant y; the image shows x to the right and z up.
    Y,
    /// Slices of constant z; the image shows x to the right and y up.
    Z,
}

impl Axis {
    /// 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }

    /// `x`, `y` or `z`.
    pub fn name(self) -> &'static str {
        ["x", "y", "z"][self.index()]
    }

    /// The axes along the image's columns (to the right) and rows (up).
    pub fn plane(self) -> (usize, usize) {
        match self {
            Axis::X => (1, 2),
            Axis::Y => (0, 2),
            Axis::Z => (0, 1),
        }
    }
}

/// Where to slice and how large the images are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SliceOptions {
    /// The axis the slices are perpendicular to.
    pub axis: Axis,
    /// Number of slices, evenly spaced strictly inside the domain: slice `k` of `n` lies at
    /// `min + (k + 1)/(n + 1) · extent`.
    pub slices: usize,
    /// Pixels along the longer side of the slice; the shorter side keeps the aspect ratio.
    pub resolution: u32,
}

impl Default for SliceOptions {
    fn default() -> Self {
        SliceOptions {
            axis: Axis::Z,
            slices: 3,
            resolution: 512,
        }
    }
}

/// One rendered image and the range of the values it shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Picture {
    /// File name, for example `sdf-slice-z-0.png`.
    pub name: String,
    /// What the image shows, for example `sdf-distance`.
    pub kind: &'static str,
    /// The image.
    pub image: Image,
    /// Smallest value shown (NaN when the image shows no data, e.g. a slice missing the mesh).
    pub min: f64,
    /// Largest value shown (NaN when the image shows no data).
    pub max: f64,
    /// The values at the two ends of the colour map.
    pub scale: [f64; 2],
    /// Where the slice lies along its axis (NaN for the histogram).
    pub position: f64,
    /// The colour map the values are drawn with.
    pub colours: ColourMap,
}

/// The colour maps of [`Picture`]s.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColourMap {
    /// [`diverging`] over `scale`.
    Diverging,
    /// [`sequential`] over `scale`.
    Sequential,
    /// [`categorical`] per integer value.
    Categorical,
    /// No colour map (the histogram).
    None,
}

/// Height in pixels of the colour bar [`Picture::with_colour_bar`] adds below an image.
pub const COLOUR_BAR: u32 = 16;

impl Picture {
    /// The image with a colour bar below it: a black line, then [`COLOUR_BAR`] − 1 rows
    /// running through the colour map from `scale[0]` (left) to `scale[1]` (right); for the
    /// categorical map one block per value from 0 to `max` (at most 10). The image itself
    /// when there is no colour map.
    pub fn with_colour_bar(&self) -> Image {
        if self.colours == ColourMap::None {
            return self.image.clone();
        }
        let (w, h) = (self.image.width, self.image.height);
        let mut img = Image::new(w, h + COLOUR_BAR, LINE);
        img.pixels[..self.image.pixels.len()].copy_from_slice(&self.image.pixels);
        let blocks = if self.max.is_finite() {
            (self.max.max(0.0) as u32 + 1).min(10)
        } else {
            1
        };
        for i in 0..w {
            let t = (f64::from(i) + 0.5) / f64::from(w);
            let c = match self.colours {
                ColourMap::Diverging => diverging(2.0 * t - 1.0),
                ColourMap::Sequential => sequential(t),
                _ => categorical((t * f64::from(blocks)) as u32),
            };
            for y in h + 1..h + COLOUR_BAR {
                img.set(i, y, c);
            }
        }
        img
    }
}

/// A slice: its plane and pixel grid.
#[derive(Debug, Clone, Copy)]
struct Slice {
    axis: Axis,
    index: usize,
    position: f64,
    /// Lower corner of the slice in (column, row) axes.
    min: [f64; 2],
    /// Upper corner.
    max: [f64; 2],
    step: [f64; 2],
    width: u32,
    height: u32,
}

impl Slice {
    /// The centre of pixel `(i, j)` (row 0 at the top, i.e. at the largest row coordinate).
    fn point(&self, i: u32, j: u32) -> [f64; 3] {
        let (u, v) = self.axis.plane();
        let mut p = [0.0; 3];
        p[self.axis.index()] = self.position;
        p[u] = self.min[0] + (f64::from(i) + 0.5) * self.step[0];
        p[v] = self.max[1] - (f64::from(j) + 0.5) * self.step[1];
        p
    }

    fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    fn name(&self, prefix: &str) -> String {
        format!("{prefix}-{}-{}.png", self.axis.name(), self.index)
    }

    /// Evaluates `f` at every pixel centre, row after row, in parallel.
    fn sample<T: Send>(&self, f: impl Fn([f64; 3]) -> T + Sync) -> Vec<T> {
        let w = self.width as usize;
        (0..self.pixels())
            .into_par_iter()
            .with_min_len(512)
            .map(|k| f(self.point((k % w) as u32, (k / w) as u32)))
            .collect()
    }
}

/// The slices of `domain` that `options` asks for.
fn slices(domain: &Aabb, options: &SliceOptions) -> Vec<Slice> {
    let a = options.axis.index();
    let (u, v) = options.axis.plane();
    let e = domain.extent();
    let longer = e[u].max(e[v]);
    let res = options.resolution.max(1);
    let side = |ext: f64| -> u32 {
        if longer > 0.0 && longer.is_finite() {
            ((f64::from(res) * ext / longer).round() as u32).clamp(1, res)
        } else {
            res
        }
    };
    let (width, height) = (side(e[u]), side(e[v]));
    let n = options.slices;
    (0..n)
        .map(|k| Slice {
            axis: options.axis,
            index: k,
            position: domain.min[a] + (k + 1) as f64 / (n + 1) as f64 * e[a],
            min: [domain.min[u], domain.min[v]],
            max: [domain.max[u], domain.max[v]],
            step: [e[u] / f64::from(width), e[v] / f64::from(height)],
            width,
            height,
        })
        .collect()
}

fn lerp(a: Rgb, b: Rgb, t: f64) -> Rgb {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    [0, 1, 2].map(|i| (f64::from(a[i]) + t * (f64::from(b[i]) - f64::from(a[i]))).round() as u8)
}

/// Piecewise linear interpolation between equally spaced colours, `t` in [0, 1].
fn ramp(stops: &[Rgb], t: f64) -> Rgb {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (stops.len() - 1) as f64;
    let k = (x.floor() as usize).min(stops.len() - 2);
    lerp(stops[k], stops[k + 1], x - k as f64)
}

/// The diverging colour map, `t` in [−1, 1]: blue at −1 (inside), white at 0, red at +1
/// (outside).
pub fn diverging(t: f64) -> Rgb {
    ramp(
        &[
            [33, 102, 172],
            [146, 197, 222],
            [247, 247, 247],
            [244, 165, 130],
            [178, 24, 43],
        ],
        0.5 * (t + 1.0),
    )
}

/// The sequential colour map, `t` in [0, 1]: from dark violet through blue and green to yellow
/// (close to viridis).
pub fn sequential(t: f64) -> Rgb {
    ramp(
        &[
            [68, 1, 84],
            [59, 82, 139],
            [33, 145, 140],
            [94, 201, 98],
            [253, 231, 37],
        ],
        t,
    )
}

/// The categorical colours of refinement generations 0, 1, 2, …: ten colours, each further
/// ten generations (two refinement cycles) darker, so no two generations up to 40 share one.
pub fn categorical(k: u32) -> Rgb {
    const COLOURS: [Rgb; 10] = [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [255, 187, 120],
        [188, 189, 34],
        [23, 190, 207],
    ];
    let base = COLOURS[k as usize % COLOURS.len()];
    let shade = 0.62f64.powi((k / 10) as i32);
    base.map(|c| (f64::from(c) * shade).round() as u8)
}

/// Smallest and largest of the finite values (NaN, NaN when there are none).
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        (f64::NAN, f64::NAN)
    } else {
        (lo, hi)
    }
}

/// The symmetric scale of a diverging map: the largest |value|, or 1 when all are zero.
fn symmetric_scale(lo: f64, hi: f64) -> f64 {
    let s = lo.abs().max(hi.abs());
    if s > 0.0 && s.is_finite() { s } else { 1.0 }
}

/// Paints `colour(value)` at every pixel with a value, [`OUTSIDE`] elsewhere.
fn paint<T: Copy>(slice: &Slice, values: &[Option<T>], colour: impl Fn(T) -> Rgb) -> Image {
    let mut img = Image::new(slice.width, slice.height, OUTSIDE);
    let w = slice.width as usize;
    for (k, v) in values.iter().enumerate() {
        if let Some(v) = *v {
            img.set((k % w) as u32, (k / w) as u32, colour(v));
        }
    }
    img
}

/// Draws [`LINE`] at every pixel `differs(this, neighbour)` holds for with one of its four
/// neighbours (with `both_sides`) or with its right or lower neighbour (otherwise: lines one
/// pixel wide).
fn draw_lines<T>(
    img: &mut Image,
    values: &[T],
    both_sides: bool,
    differs: impl Fn(&T, &T) -> bool,
) {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut marks = vec![false; values.len()];
    for j in 0..h {
        for i in 0..w {
            let k = j * w + i;
            if i + 1 < w && differs(&values[k], &values[k + 1]) {
                marks[k] = true;
                marks[k + 1] |= both_sides;
            }
            if j + 1 < h && differs(&values[k], &values[k + w]) {
                marks[k] = true;
                marks[k + w] |= both_sides;
            }
        }
    }
    for (k, m) in marks.iter().enumerate() {
        if *m {
            img.set((k % w) as u32, (k / w) as u32, LINE);
        }
    }
}

/// Sign changes between two values that both exist: the zero contour.
fn sign_change(a: &Option<f64>, b: &Option<f64>) -> bool {
    matches!((a, b), (Some(a), Some(b)) if (*a < 0.0) != (*b < 0.0))
}

/// A diverging picture of a signed field with its zero contour.
fn signed_picture(
    slice: &Slice,
    values: &[Option<f64>],
    name: String,
    kind: &'static str,
) -> Picture {
    let (lo, hi) = range(values.iter().flatten().copied());
    let s = symmetric_scale(lo, hi);
    let mut image = paint(slice, values, |d| diverging(d / s));
    draw_lines(&mut image, values, true, sign_change);
    Picture {
        name,
        kind,
        image,
        min: lo,
        max: hi,
        scale: [-s, s],
        position: slice.position,
        colours: ColourMap::Diverging,
    }
}

/// The leaf cell of an hp-SDF that holds the field-frame point `q` (clamped into the
/// domain): an identifier (its node index, low 32 bits: enough to tell neighbouring cells
/// apart), degree and depth (0 for a base cell), by the same descent as the runtime's query.
fn locate_leaf(view: &HpSdfView<'_>, q: [f64; 3]) -> (u32, u32, u32) {
    let domain = view.domain();
    let e = domain.extent();
    let grid = view.grid();
    let mut cell = [0usize; 3];
    let mut u = [0.0; 3];
    for a in 0..3 {
        let x = ((q[a] - domain.min[a]) / e[a] * f64::from(grid[a])).max(0.0);
        let c = (x.floor() as u32).min(grid[a].saturating_sub(1));
        cell[a] = c as usize;
        u[a] = (x - f64::from(c)).clamp(0.0, 1.0);
    }
    let root = cell[0] + grid[0] as usize * (cell[1] + grid[1] as usize * cell[2]);
    let nodes = view.nodes();
    let mut index = root as u64;
    let mut node = nodes.get(root).copied().unwrap_or(LEAF_BIT);
    let mut depth = 0;
    // Validation bounds the depth by l_max; the cap only guards the loop.
    while node & LEAF_BIT == 0 && depth <= view.l_max() {
        let mut child = node;
        for (a, ua) in u.iter_mut().enumerate() {
            let t = 2.0 * *ua;
            let upper = u32::from(t >= 1.0);
            child = child.wrapping_add(u64::from(upper << a));
            *ua = t - f64::from(upper);
        }
        depth += 1;
        index = child;
        node = usize::try_from(child)
            .ok()
            .and_then(|c| nodes.get(c).copied())
            .unwrap_or(LEAF_BIT);
    }
    let (_, degree) = unpack_leaf(node);
    (index as u32, degree, depth)
}

/// The smallest and largest degree and depth of any leaf of the tree (from the leaf cells of
/// [`crate::inspect_scene::hp_sdf_cells`]; `[0, 0]` for an empty tree).
fn leaf_ranges(view: &HpSdfView<'_>) -> ([u32; 2], [u32; 2]) {
    let cells = crate::inspect_scene::hp_sdf_cells(view);
    let span = |f: fn(&crate::inspect_scene::CellBox) -> u32| {
        cells
            .iter()
            .map(f)
            .fold(None, |r: Option<[u32; 2]>, v| {
                Some(r.map_or([v, v], |[lo, hi]| [lo.min(v), hi.max(v)]))
            })
            .unwrap_or([0, 0])
    };
    (span(|c| c.degree), span(|c| c.depth))
}

/// A sequential picture of an integer per pixel, the colour map spanning `span` (the range
/// over the whole asset), with cell boundaries drawn where the cell id changes.
fn cell_picture(
    slice: &Slice,
    cells: &[(u32, u32)],
    span: [u32; 2],
    name: String,
    kind: &'static str,
) -> Picture {
    let values: Vec<Option<u32>> = cells.iter().map(|c| Some(c.1)).collect();
    let (lo, hi) = range(cells.iter().map(|c| f64::from(c.1)));
    let bottom = f64::from(span[0]);
    let top = f64::from(span[1]).max(bottom + 1.0);
    let mut image = paint(slice, &values, |v| {
        sequential((f64::from(v) - bottom) / (top - bottom))
    });
    draw_lines(&mut image, cells, false, |a, b| a.0 != b.0);
    Picture {
        name,
        kind,
        image,
        min: lo,
        max: hi,
        scale: [bottom, top],
        position: slice.position,
        colours: ColourMap::Sequential,
    }
}

/// The pictures of an hp-SDF, per slice: `sdf-slice-A-K.png` (the distance in the query frame,
/// diverging, symmetric scale max |d| on the slice, zero contour), `sdf-degree-A-K.png` (leaf
/// degree) and `sdf-depth-A-K.png` (leaf depth, 0 for a base cell), the latter two with the
/// leaf cells' boundaries and a sequential colour map from the smallest to the largest degree
/// (depth) of any leaf of the asset (one more than the smallest when all are equal), so that
/// the slices of one asset compare.
pub fn hp_sdf_pictures(view: &HpSdfView<'_>, options: &SliceOptions) -> Vec<Picture> {
    let sdf = HpSdfRef::from_view(view);
    let to_field = view.query_map();
    let (degree_span, depth_span) = leaf_ranges(view);
    let mut out = Vec::new();
    for s in slices(&sdf.domain(), options) {
        let samples = s.sample(|p| {
            let d = sdf.distance(&Point3::new(p[0], p[1], p[2]));
            (d, locate_leaf(view, to_field.apply(p)))
        });
        let distance: Vec<Option<f64>> = samples.iter().map(|x| Some(x.0)).collect();
        out.push(signed_picture(
            &s,
            &distance,
            s.name("sdf-slice"),
            "sdf-distance",
        ));
        let degrees: Vec<(u32, u32)> = samples.iter().map(|x| (x.1.0, x.1.1)).collect();
        out.push(cell_picture(
            &s,
            &degrees,
            degree_span,
            s.name("sdf-degree"),
            "sdf-degree",
        ));
        let depths: Vec<(u32, u32)> = samples.iter().map(|x| (x.1.0, x.1.2)).collect();
        out.push(cell_picture(
            &s,
            &depths,
            depth_span,
            s.name("sdf-depth"),
            "sdf-depth",
        ));
    }
    out
}

/// The pictures of a density map, per slice: `density-rho-A-K.png` (ρB, sequential, 0 … ρ0)
/// and `density-phi-A-K.png` (Φ, diverging, symmetric scale, zero contour), both neutral grey
/// outside the kept cells.
pub fn density_pictures(map: &DensityMapRef<'_>, options: &SliceOptions) -> Vec<Picture> {
    let rest = map.rest_density();
    let mut out = Vec::new();
    for s in slices(&map.domain(), options) {
        let samples = s.sample(|p| {
            let b = map.sample(&Point3::new(p[0], p[1], p[2]));
            b.in_band.then_some((b.phi, b.rho))
        });
        let rho: Vec<Option<f64>> = samples.iter().map(|x| x.map(|v| v.1)).collect();
        let (lo, hi) = range(rho.iter().flatten().copied());
        let image = paint(&s, &rho, |r| sequential(r / rest));
        out.push(Picture {
            name: s.name("density-rho"),
            kind: "density-rho",
            image,
            min: lo,
            max: hi,
            scale: [0.0, rest],
            position: s.position,
            colours: ColourMap::Sequential,
        });
        let phi: Vec<Option<f64>> = samples.iter().map(|x| x.map(|v| v.0)).collect();
        out.push(signed_picture(
            &s,
            &phi,
            s.name("density-phi"),
            "density-phi",
        ));
    }
    out
}

/// No tetrahedron at a pixel.
const NO_TET: u32 = u32::MAX;

/// For every pixel of `slice`, the last tetrahedron (in index order) whose cross-section with
/// the slice's plane covers the pixel centre, or [`NO_TET`].
fn raster_tets(slice: &Slice, vertices: &[[f64; 3]], tets: &[[u32; 4]]) -> Vec<u32> {
    let a = slice.axis.index();
    let (u, v) = slice.axis.plane();
    let mut owner = vec![NO_TET; slice.pixels()];
    let w = slice.width as usize;
    let mut poly: Vec<[f64; 2]> = Vec::with_capacity(4);
    for (t, tet) in tets.iter().enumerate() {
        let p = tet.map(|i| vertices.get(i as usize).copied().unwrap_or([f64::NAN; 3]));
        let s = p.map(|q| q[a] - slice.position);
        if s.iter().all(|&x| x > 0.0) || s.iter().all(|&x| x < 0.0) || s.iter().any(|x| x.is_nan())
        {
            continue;
        }
        poly.clear();
        for k in 0..4 {
            if s[k] == 0.0 {
                poly.push([p[k][u], p[k][v]]);
            }
        }
        for [i, j] in seam_runtime::tet_quality::EDGES {
            if (s[i] < 0.0 && s[j] > 0.0) || (s[i] > 0.0 && s[j] < 0.0) {
                let f = s[i] / (s[i] - s[j]);
                poly.push([
                    p[i][u] + f * (p[j][u] - p[i][u]),
                    p[i][v] + f * (p[j][v] - p[i][v]),
                ]);
            }
        }
        if poly.len() < 3 {
            continue;
        }
        let n = poly.len() as f64;
        let c = poly
            .iter()
            .fold([0.0, 0.0], |c, q| [c[0] + q[0] / n, c[1] + q[1] / n]);
        poly.sort_by(|x, y| {
            let ax = (x[1] - c[1]).atan2(x[0] - c[0]);
            let ay = (y[1] - c[1]).atan2(y[0] - c[0]);
            ax.total_cmp(&ay)
        });
        let (lo, hi) = poly.iter().fold(
            ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
            |(lo, hi), q| {
                (
                    [lo[0].min(q[0]), lo[1].min(q[1])],
                    [hi[0].max(q[0]), hi[1].max(q[1])],
                )
            },
        );
        let size = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let eps = 1e-9 * size * size;
        // Columns and rows whose centres may lie in the polygon's box.
        let col = |x: f64| (x - slice.min[0]) / slice.step[0] - 0.5;
        let row = |y: f64| (slice.max[1] - y) / slice.step[1] - 0.5;
        let i0 = col(lo[0]).ceil().max(0.0) as usize;
        let i1 = (col(hi[0]).floor().min(f64::from(slice.width) - 1.0)).max(-1.0);
        let j0 = row(hi[1]).ceil().max(0.0) as usize;
        let j1 = (row(lo[1]).floor().min(f64::from(slice.height) - 1.0)).max(-1.0);
        if i1 < 0.0 || j1 < 0.0 {
            continue;
        }
        let (i1, j1) = (i1 as usize, j1 as usize);
        for j in j0..=j1 {
            for i in i0..=i1 {
                let q = slice.point(i as u32, j as u32);
                let x = [q[u], q[v]];
                let inside = (0..poly.len()).all(|k| {
                    let p0 = poly[k];
                    let p1 = poly[(k + 1) % poly.len()];
                    (p1[0] - p0[0]) * (x[1] - p0[1]) - (p1[1] - p0[1]) * (x[0] - p0[0]) >= -eps
                });
                if inside {
                    owner[j * w + i] = t as u32;
                }
            }
        }
    }
    owner
}

/// Size of the dihedral angle histogram image.
pub const HISTOGRAM_SIZE: (u32, u32) = (690, 400);

/// Number of 2° bins of the dihedral angle histograms, over 0° … 180°.
pub const DIHEDRAL_BINS: usize = 90;

/// Counts of the finite `angles` (degrees) in [`DIHEDRAL_BINS`] bins of 2° over 0° … 180°
/// (bin `b` holds [2b, 2b + 2); values outside go to the first or last bin).
pub fn dihedral_bins(angles: impl Iterator<Item = f64>) -> Vec<u64> {
    let mut counts = vec![0u64; DIHEDRAL_BINS];
    for a in angles.filter(|a| a.is_finite()) {
        counts[((a / 2.0).floor().max(0.0) as usize).min(DIHEDRAL_BINS - 1)] += 1;
    }
    counts
}

/// Draws the histogram of dihedral angles (0°…180°, 2° bins).
fn histogram(angles: &[f64]) -> Image {
    let (w, h) = HISTOGRAM_SIZE;
    let (left, right, top, bottom) = (40u32, 20u32, 20u32, 30u32);
    let plot_w = w - left - right;
    let plot_h = h - top - bottom;
    let counts = dihedral_bins(angles.iter().copied());
    let most = counts.iter().copied().max().unwrap_or(0).max(1);
    let mut img = Image::new(w, h, [255, 255, 255]);
    let x_of = |deg: f64| left + ((deg / 180.0 * f64::from(plot_w)).round() as u32).min(plot_w);
    let base = top + plot_h;
    for (b, &c) in counts.iter().enumerate() {
        let height = (c as f64 / most as f64 * f64::from(plot_h)).round() as u32;
        let (x0, x1) = (x_of(2.0 * b as f64), x_of(2.0 * (b + 1) as f64));
        for x in x0..x1 {
            for y in base - height..base {
                // A one-pixel gap between bars.
                let colour = if x + 1 == x1 {
                    [200, 200, 200]
                } else {
                    [70, 130, 180]
                };
                img.set(x, y, colour);
            }
        }
    }
    // The Labelle–Shewchuk bounds of isosurface stuffing.
    for deg in [MIN_DIHEDRAL_DEG, MAX_DIHEDRAL_DEG] {
        let x = x_of(deg);
        for y in top..base {
            img.set(x, y, [214, 39, 40]);
        }
    }
    // Axes, ticks every 10° (longer every 30°).
    for x in left..=left + plot_w {
        img.set(x, base, LINE);
    }
    for y in top..=base {
        img.set(left - 1, y, LINE);
    }
    for k in 0..=18 {
        let x = x_of(10.0 * f64::from(k));
        let len = if k % 3 == 0 { 8 } else { 4 };
        for y in base..=base + len {
            img.set(x, y, LINE);
        }
    }
    img
}

/// The six dihedral angles (degrees) of every tetrahedron of `mesh`, in parallel.
pub fn tet_dihedral_angles(mesh: &TetMesh<'_>) -> Vec<[f64; 6]> {
    let vertices = mesh.vertices();
    let corners =
        |t: &[u32; 4]| t.map(|i| vertices.get(i as usize).copied().unwrap_or([f64::NAN; 3]));
    mesh.tets()
        .par_iter()
        .with_min_len(1024)
        .map(|t| dihedral_angles(&corners(t)))
        .collect()
}

/// The pictures of a tet mesh: per slice `tets-quality-A-K.png` (each tetrahedron cut by the
/// plane coloured by its minimum dihedral angle, sequential, 0° … 70.53°) and
/// `tets-generation-A-K.png` (by refinement generation, categorical colours), with the cut's
/// edges in black and neutral grey outside the mesh; then `tets-dihedral-histogram.png`: all
/// dihedral angles in 2° bins over 0°…180°, with red lines at 10.78° and 164.74°.
pub fn tet_pictures(mesh: &TetMesh<'_>, options: &SliceOptions) -> Vec<Picture> {
    let vertices = mesh.vertices();
    let tets = mesh.tets();
    let angles = tet_dihedral_angles(mesh);
    let quality: Vec<f64> = angles
        .iter()
        .map(|a| a.iter().copied().fold(f64::INFINITY, f64::min))
        .collect();
    let generation: Vec<u32> = mesh
        .refinement()
        .iter()
        .map(|r| (r & GENERATION_MASK) as u32)
        .collect();
    let mut out = Vec::new();
    for s in slices(&mesh.bounds(), options) {
        let owner = raster_tets(&s, vertices, tets);
        let tet_of = |o: u32| (o != NO_TET).then_some(o as usize);
        let q: Vec<Option<f64>> = owner
            .iter()
            .map(|&o| tet_of(o).map(|t| quality[t]))
            .collect();
        let (lo, hi) = range(q.iter().flatten().copied());
        let mut image = paint(&s, &q, |a| sequential(a / REGULAR_DIHEDRAL_DEG));
        draw_lines(&mut image, &owner, false, |a, b| a != b);
        out.push(Picture {
            name: s.name("tets-quality"),
            kind: "tets-min-dihedral",
            image,
            min: lo,
            max: hi,
            scale: [0.0, REGULAR_DIHEDRAL_DEG],
            position: s.position,
            colours: ColourMap::Sequential,
        });
        let g: Vec<Option<u32>> = owner
            .iter()
            .map(|&o| tet_of(o).map(|t| generation.get(t).copied().unwrap_or(0)))
            .collect();
        let (lo, hi) = range(g.iter().flatten().map(|&v| f64::from(v)));
        let mut image = paint(&s, &g, categorical);
        draw_lines(&mut image, &owner, false, |a, b| a != b);
        out.push(Picture {
            name: s.name("tets-generation"),
            kind: "tets-generation",
            image,
            min: lo,
            max: hi,
            scale: [0.0, GENERATION_MASK as f64],
            position: s.position,
            colours: ColourMap::Categorical,
        });
    }
    let all: Vec<f64> = angles.iter().flatten().copied().collect();
    let (lo, hi) = range(all.iter().copied());
    out.push(Picture {
        name: "tets-dihedral-histogram.png".to_owned(),
        kind: "tets-dihedral-histogram",
        image: histogram(&all),
        min: lo,
        max: hi,
        scale: [0.0, 180.0],
        position: f64::NAN,
        colours: ColourMap::None,
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_maps_have_the_documented_ends() {
        assert_eq!(diverging(-1.0), [33, 102, 172]);
        assert_eq!(diverging(0.0), [247, 247, 247]);
        assert_eq!(diverging(1.0), [178, 24, 43]);
        assert_eq!(diverging(f64::NAN), diverging(-1.0));
        assert_eq!(sequential(0.0), [68, 1, 84]);
        assert_eq!(sequential(2.0), [253, 231, 37]);
        assert_ne!(categorical(0), categorical(1));
        assert_ne!(categorical(0), categorical(10));
        assert_ne!(categorical(10), categorical(20));
    }

    #[test]
    fn slices_lie_strictly_inside_and_keep_the_aspect_ratio() {
        let d = Aabb::new([0.0, 0.0, 0.0], [4.0, 2.0, 1.0]);
        let s = slices(
            &d,
            &SliceOptions {
                axis: Axis::Z,
                slices: 3,
                resolution: 100,
            },
        );
        let pos: Vec<f64> = s.iter().map(|s| s.position).collect();
        assert_eq!(pos, [0.25, 0.5, 0.75]);
        assert_eq!((s[0].width, s[0].height), (100, 50));
        let p = s[0].point(0, 0);
        assert!((p[0] - 0.02).abs() < 1e-12 && (p[1] - 1.98).abs() < 1e-12);
        let s = slices(
            &d,
            &SliceOptions {
                axis: Axis::X,
                slices: 1,
                resolution: 10,
            },
        );
        assert_eq!((s[0].width, s[0].height, s[0].position), (10, 5, 2.0));
    }

    #[test]
    fn png_encoding_is_deterministic() {
        let mut img = Image::new(3, 2, OUTSIDE);
        img.set(1, 1, [1, 2, 3]);
        assert_eq!(img.pixel(1, 1), [1, 2, 3]);
        let a = img.to_png().unwrap();
        assert_eq!(a, img.to_png().unwrap());
        assert_eq!(&a[..8], b"\x89PNG\r\n\x1a\n");
    }
}
