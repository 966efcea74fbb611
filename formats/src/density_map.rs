//! The `density-map` asset kind: sparse cubic serendipity fields of the boundary density ρB,
//! the signed distance Φ and optionally the boundary volume of SPH boundaries (thesis
//! Sect. 7.4–7.5).
//!
//! A regular grid of `nx × ny × nz` cells of size `h` covers the domain. Each cell is a
//! 32-node serendipity element (`seam_runtime::serendipity`): 8 corners and 2 nodes on each of
//! its 12 edges. Nodes are shared by neighbouring cells, so the fields are C⁰.
//!
//! **Node ownership.** Every lattice point `(i, j, k)`, `0 ≤ i ≤ nx` etc., *owns* 7 nodes: the
//! corner at the point, and the two nodes at ⅓ and ⅔ of the three edges that leave it in the
//! +x, +y and +z directions (slots 0; 1, 2; 3, 4; 5, 6). Cell `(i, j, k)` reads its 32 nodes
//! from the 8 owners `(i + dx, j + dy, k + dz)`: corners from all 8, its x-edges from the 4
//! owners with `dx = 0`, y-edges from those with `dy = 0`, z-edges from those with `dz = 0`.
//! Node indices are therefore computed from cell coordinates; nothing per cell is stored.
//!
//! **Sparsity.** The owner lattice is cut into bricks of 4 × 4 × 4 points. Only bricks that
//! own a node of a kept cell are stored, densely. Per stored brick: 64 owners × 7 nodes ×
//! `F` fields, and a 64-bit mask of the kept cells among the brick's 4³ cells.
//!
//! Sections (layout version 1.0, docs/format.md):
//!
//! | tag      | type       | count             | content |
//! |----------|------------|-------------------|---------|
//! | `domain` | f64x3      | 2                 | the grid's box (source mesh units) |
//! | `grid`   | u32        | 3                 | cells per axis `[nx, ny, nz]` |
//! | `params` | f64        | 2                 | `[r, ρ0]`: kernel support radius and rest density |
//! | `fields` | u32        | 1                 | `F`: 2 (Φ, ρB) or 3 (Φ, ρB, V) values per node |
//! | `bricks` | u32        | ⌈(n+1)/4⌉ per axis| slot of each brick, or `u32::MAX` when not stored |
//! | `kept`   | u64        | slots             | per slot, bit `lx + 4 (ly + 4 lz)`: cell kept |
//! | `nodes`  | f32 or f64 | slots × 64 × 7 × F | per slot, owner `lx + 4 (ly + 4 lz)`, node slot, field |

use crate::container::Container;
use crate::error::Result;
use crate::geometry::Aabb;
use crate::kind::AssetKind;
use crate::manifest::Manifest;
use crate::section::{ElementType, Tag};
use crate::view::{self, ViewSpec};
use crate::writer::{ContainerWriter, SectionOptions};

/// Layout version (major, minor) written by this crate.
pub const VERSION: (u16, u16) = (1, 0);
/// `domain`: min and max corner.
pub const DOMAIN: Tag = Tag::new("domain");
/// `grid`: cells per axis.
pub const GRID: Tag = Tag::new("grid");
/// `params`: `[r, ρ0]`.
pub const PARAMS: Tag = Tag::new("params");
/// `fields`: values per node.
pub const FIELDS: Tag = Tag::new("fields");
/// `bricks`: slot per brick.
pub const BRICKS: Tag = Tag::new("bricks");
/// `kept`: kept-cell masks per slot.
pub const KEPT: Tag = Tag::new("kept");
/// `nodes`: node values per slot.
pub const NODES: Tag = Tag::new("nodes");

/// The rules of the kind.
pub const SPEC: ViewSpec = ViewSpec {
    kind: AssetKind::DensityMap,
    major: VERSION.0,
    required: &[DOMAIN, GRID, PARAMS, FIELDS, BRICKS, KEPT, NODES],
    optional: &[],
};

/// Owner lattice points per brick edge.
pub const BRICK: usize = 4;
/// Owners per brick.
pub const BRICK_OWNERS: usize = BRICK * BRICK * BRICK;
/// Nodes per owner.
pub const OWNED: usize = 7;
/// A brick that is not stored.
pub const NO_SLOT: u32 = u32::MAX;
/// Largest grid extent per axis (cells).
pub const MAX_CELLS: u32 = 1 << 16;

/// Node values in their stored precision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NodeValues<'a> {
    /// Single precision.
    F32(&'a [f32]),
    /// Double precision.
    F64(&'a [f64]),
}

impl NodeValues<'_> {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            NodeValues::F32(v) => v.len(),
            NodeValues::F64(v) => v.len(),
        }
    }
    /// `true` when empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Bricks per axis of the owner lattice of a grid of `cells` cells per axis.
pub fn brick_counts(cells: [u32; 3]) -> [usize; 3] {
    cells.map(|n| (n as usize + 1).div_ceil(BRICK))
}

/// Every kept cell of the sparse layout: `(slot, cell)` with the cell's grid coordinates
/// `[i, j, k]`, for bricks in order (x fastest) and the cells of a brick in bit order
/// (`lx + 4 (ly + 4 lz)`). `counts` are the bricks per axis ([`brick_counts`]); slots without
/// a `kept` mask are skipped. Coordinates are not checked against the grid (validation does
/// that with this same enumeration).
///
/// ```
/// use seam_formats::density_map::{NO_SLOT, kept_cells};
/// // Two bricks along x; only the second is stored, keeping its cells 0 and 5.
/// let cells: Vec<_> = kept_cells(&[NO_SLOT, 0], &[1 | 1 << 5], [2, 1, 1]).collect();
/// assert_eq!(cells, [(0, [4, 0, 0]), (0, [5, 1, 0])]);
/// ```
pub fn kept_cells<'a>(
    bricks: &'a [u32],
    kept: &'a [u64],
    counts: [usize; 3],
) -> impl Iterator<Item = (u32, [usize; 3])> + 'a {
    bricks.iter().enumerate().flat_map(move |(b, &slot)| {
        let mask = if slot == NO_SLOT {
            0
        } else {
            kept.get(slot as usize).copied().unwrap_or(0)
        };
        let bc = [
            b % counts[0].max(1),
            (b / counts[0].max(1)) % counts[1].max(1),
            b / (counts[0].max(1) * counts[1].max(1)),
        ];
        (0..64usize)
            .filter(move |bit| mask >> bit & 1 == 1)
            .map(move |bit| {
                let l = [bit % BRICK, (bit / BRICK) % BRICK, bit / (BRICK * BRICK)];
                (slot, [0, 1, 2].map(|a| bc[a] * BRICK + l[a]))
            })
    })
}

/// A validated, zero-copy view of a `density-map` container.
///
/// Validation checks the grid and domain, that `bricks` has one entry per brick with every
/// slot in range and no slot used twice, that `kept` and `nodes` have the sizes the slots
/// imply, that kept cells lie inside the grid, and that the 8 owners of every kept cell are
/// stored — so that a lookup can never index out of bounds.
#[derive(Debug, Clone, Copy)]
pub struct DensityMapView<'a> {
    domain: Aabb,
    grid: [u32; 3],
    radius: f64,
    rest_density: f64,
    fields: usize,
    bricks: &'a [u32],
    kept: &'a [u64],
    nodes: NodeValues<'a>,
}

impl<'a> DensityMapView<'a> {
    /// Validates `container` as a density map.
    pub fn new(container: &'a Container) -> Result<DensityMapView<'a>> {
        SPEC.check(container)?;
        let invalid = |tag: Tag, problem: String| {
            view::invalid(container, AssetKind::DensityMap, tag, problem)
        };
        let domain = view::read_box(container, AssetKind::DensityMap, DOMAIN, 1e100)?;
        let grid = view::read_u32x3(container, AssetKind::DensityMap, GRID)?;
        let sane = |v: f64| v.abs() <= 1e100;
        if grid.iter().any(|&n| n == 0 || n > MAX_CELLS) {
            return Err(invalid(
                GRID,
                format!("{grid:?}: every axis needs 1..={MAX_CELLS} cells"),
            ));
        }
        let params = container.section::<f64>(PARAMS)?;
        let &[radius, rest_density] = params else {
            return Err(invalid(
                PARAMS,
                format!("holds {} values, expected [r, ρ0]", params.len()),
            ));
        };
        if !(radius > 0.0 && sane(radius) && rest_density > 0.0 && sane(rest_density)) {
            return Err(invalid(
                PARAMS,
                format!("r = {radius}, ρ0 = {rest_density} must be positive and finite"),
            ));
        }
        let fields = match container.section::<u32>(FIELDS)? {
            &[f] if f == 2 || f == 3 => f as usize,
            other => return Err(invalid(FIELDS, format!("{other:?}: expected [2] or [3]"))),
        };
        let counts = brick_counts(grid);
        let n_bricks = counts[0] * counts[1] * counts[2];
        let bricks = container.section::<u32>(BRICKS)?;
        if bricks.len() != n_bricks {
            return Err(invalid(
                BRICKS,
                format!(
                    "holds {} entries, the grid has {n_bricks} bricks",
                    bricks.len()
                ),
            ));
        }
        let kept = container.section::<u64>(KEPT)?;
        let slots = kept.len();
        let mut used = vec![false; slots];
        for (b, &s) in bricks.iter().enumerate() {
            if s == NO_SLOT {
                continue;
            }
            match used.get_mut(s as usize) {
                Some(u) if !*u => *u = true,
                Some(_) => return Err(invalid(BRICKS, format!("brick {b} repeats slot {s}"))),
                None => {
                    return Err(invalid(
                        BRICKS,
                        format!("brick {b} names slot {s} of {slots}"),
                    ));
                }
            }
        }
        if let Some(s) = used.iter().position(|u| !u) {
            return Err(invalid(KEPT, format!("slot {s} belongs to no brick")));
        }
        let info = container.info(NODES)?;
        let nodes = match info.element_type {
            ElementType::F32 => NodeValues::F32(container.section::<f32>(NODES)?),
            ElementType::F64 => NodeValues::F64(container.section::<f64>(NODES)?),
            other => {
                return Err(invalid(
                    NODES,
                    format!("holds {other}, expected f32 or f64"),
                ));
            }
        };
        let per_slot = BRICK_OWNERS * OWNED * fields;
        if Some(nodes.len()) != slots.checked_mul(per_slot) {
            return Err(invalid(
                NODES,
                format!(
                    "holds {} values, {slots} slots need {}",
                    nodes.len(),
                    slots * per_slot
                ),
            ));
        }
        let bad = match nodes {
            NodeValues::F32(v) => v
                .iter()
                .position(|x| !x.is_finite() || f64::from(x.abs()) > 1e100),
            NodeValues::F64(v) => v.iter().position(|x| !x.is_finite() || x.abs() > 1e100),
        };
        if let Some(i) = bad {
            return Err(invalid(
                NODES,
                format!("value {i} is not finite within ±1e100"),
            ));
        }
        // Every kept cell lies in the grid and has all 8 owners stored.
        for (s, cell) in kept_cells(bricks, kept, counts) {
            if (0..3).any(|a| cell[a] >= grid[a] as usize) {
                return Err(invalid(
                    KEPT,
                    format!("slot {s} keeps cell {cell:?} outside the grid {grid:?}"),
                ));
            }
            for d in 0..8 {
                let owner = [
                    cell[0] + (d & 1),
                    cell[1] + (d >> 1 & 1),
                    cell[2] + (d >> 2 & 1),
                ];
                let ob = owner.map(|v| v / BRICK);
                let idx = ob[0] + counts[0] * (ob[1] + counts[1] * ob[2]);
                if bricks.get(idx).is_none_or(|&s| s == NO_SLOT) {
                    return Err(invalid(
                        BRICKS,
                        format!(
                            "kept cell {cell:?} needs owner {owner:?}, whose brick is not stored"
                        ),
                    ));
                }
            }
        }
        Ok(DensityMapView {
            domain,
            grid,
            radius,
            rest_density,
            fields,
            bricks,
            kept,
            nodes,
        })
    }

    /// The grid's box.
    pub fn domain(&self) -> Aabb {
        self.domain
    }
    /// Cells per axis.
    pub fn grid(&self) -> [u32; 3] {
        self.grid
    }
    /// Kernel support radius r.
    pub fn radius(&self) -> f64 {
        self.radius
    }
    /// Rest density ρ0.
    pub fn rest_density(&self) -> f64 {
        self.rest_density
    }
    /// Values per node: 2 (Φ, ρB) or 3 (Φ, ρB, V).
    pub fn fields(&self) -> usize {
        self.fields
    }
    /// Slot per brick.
    pub fn bricks(&self) -> &'a [u32] {
        self.bricks
    }
    /// Kept-cell masks per slot.
    pub fn kept(&self) -> &'a [u64] {
        self.kept
    }
    /// Node values.
    pub fn nodes(&self) -> NodeValues<'a> {
        self.nodes
    }
    /// The kept cells as `(slot, [i, j, k])` ([`kept_cells`]; all inside the grid).
    pub fn kept_cell_indices(&self) -> impl Iterator<Item = (u32, [usize; 3])> + 'a {
        kept_cells(self.bricks, self.kept, brick_counts(self.grid))
    }

    /// Number of kept cells.
    pub fn kept_cells(&self) -> u64 {
        self.kept.iter().map(|m| u64::from(m.count_ones())).sum()
    }
}

/// Node values to write.
#[derive(Debug, Clone, Copy)]
pub enum NodeValuesRef<'a> {
    /// Single precision.
    F32(&'a [f32]),
    /// Double precision.
    F64(&'a [f64]),
}

/// The parts of a density map to write.
#[derive(Debug, Clone, Copy)]
pub struct DensityMapParts<'a> {
    /// The grid's box.
    pub domain: Aabb,
    /// Cells per axis.
    pub grid: [u32; 3],
    /// Support radius r.
    pub radius: f64,
    /// Rest density ρ0.
    pub rest_density: f64,
    /// 2 or 3.
    pub fields: u32,
    /// Slot per brick.
    pub bricks: &'a [u32],
    /// Kept masks per slot.
    pub kept: &'a [u64],
    /// Node values per slot.
    pub nodes: NodeValuesRef<'a>,
}

/// A writer for a density map. `manifest.kind` must be `density-map`.
pub fn writer<'a>(
    parts: &DensityMapParts<'a>,
    manifest: &Manifest,
    options: SectionOptions,
) -> Result<ContainerWriter<'a>> {
    let mut manifest = manifest.clone();
    manifest.domain = Some(parts.domain);
    let o = options.critical();
    let mut w = ContainerWriter::new(AssetKind::DensityMap, VERSION, &manifest);
    w.add_owned(DOMAIN, vec![parts.domain.min, parts.domain.max], o)?;
    w.add_owned(GRID, parts.grid.to_vec(), o)?;
    w.add_owned(PARAMS, vec![parts.radius, parts.rest_density], o)?;
    w.add_owned(FIELDS, vec![parts.fields], o)?;
    w.add(BRICKS, parts.bricks, o)?;
    w.add(KEPT, parts.kept, o)?;
    match parts.nodes {
        NodeValuesRef::F32(v) => w.add(NODES, v, o)?,
        NodeValuesRef::F64(v) => w.add(NODES, v, o)?,
    };
    Ok(w)
}
