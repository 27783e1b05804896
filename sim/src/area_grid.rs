//! A per-scene grid over the drivable map that answers "which polygons strictly contain this point" with, for
//! most points, one cell lookup and no polygon test.
//!
//! The scheme. The drivable map's bounding box is cut into square cells (1 m, coarser for maps wider than 512 m).
//! For each polygon, every cell that one of its edges comes within [`MARGIN_M`] of is a *boundary* cell of that
//! polygon; in each row of the polygon's bounding box, a run of consecutive non-boundary cells is wholly inside
//! or wholly outside the polygon (no edge comes near it), and the exact test of one cell centre, far from every
//! edge, says which. A cell then lists the polygons it is inside of, and the polygons it is a boundary cell of.
//! A query point maps to its cell: listed *inside* polygons contain it, listed *boundary* polygons get the cell's
//! local test, no other polygon contains it (a point outside the grid is outside every polygon). The local test
//! ([`Candidate`]) looks only at the few edges that come near the cell: a reference point of the cell, far from
//! them, has its answer from the exact test, and the query point's answer differs from it by the parity of the
//! edges the segment between them crosses; a point within two micrometres of a near edge's line gets the exact
//! [`Polygon::contains_point`](crate::geometry::Polygon::contains_point) test instead. Because every shortcut is at
//! least a micrometre away from any edge, the answers are the exact test's answers, bit for bit the same
//! decisions.
//!
//! Building a tile takes the exact test once per polygon and tile where it can: the answers at the run centres and
//! the reference points follow from one another by the same parity rule, each from the previous point of its row
//! (or, for a row's first, from the previous row's first) over the near edges of the cells between them; the exact
//! test decides a point the rule cannot (one too close to such an edge's line).
//!
//! Cells are classified lazily, a tile of [`TILE_CELLS`] × [`TILE_CELLS`] cells at a time, on the first query that
//! lands in the tile: a rollout touches a few dozen tiles of a map several hundred wide, so a scene pays only for
//! the cells its rollouts visit. A tile's classification depends on the map and the tile alone (a run of
//! non-boundary cells cut at a tile's side is still wholly inside or outside), so which query builds it, and on
//! which thread, never changes an answer.
//!
//! The grid pays for itself after some tens of rollouts of the same scene; [`DrivableMap`] makes it after
//! [`GRID_AFTER_ROLLOUTS`](crate::drivable_map::GRID_AFTER_ROLLOUTS) of them (see
//! [`DrivableMap::grid_for_rollout`]).
//!
//! # Examples
//!
//! ```
//! use sim::area_grid::AreaGrid;
//! use sim::drivable_map::{DrivableEntry, DrivableMap, MapLayer};
//! use sim::geometry::{Point, Polygon};
//! let square = |x0: f64| {
//!     Polygon::new(vec![
//!         Point::new(x0, 0.0), Point::new(x0 + 10.0, 0.0), Point::new(x0 + 10.0, 10.0), Point::new(x0, 10.0),
//!     ])
//!     .unwrap()
//! };
//! let entry = |x0: f64| DrivableEntry { token: "r".into(), layer: MapLayer::Roadblock, polygon: square(x0), lane: None };
//! let map = DrivableMap::new(vec![entry(0.0), entry(8.0)]);
//! let grid = AreaGrid::build(&map).unwrap();
//! let mut inside = Vec::new();
//! grid.for_each_containing(&map, &Point::new(9.0, 5.0), |e| inside.push(e));
//! assert_eq!(inside, [0, 1]);
//! inside.clear();
//! grid.for_each_containing(&map, &Point::new(10.0, 5.0), |e| inside.push(e)); // on the first one's edge
//! assert_eq!(inside, [1]);
//! ```

use std::sync::OnceLock;

use crate::drivable_map::DrivableMap;
use crate::geometry::{next_index, orient, Aabb, Point};

/// How close an edge may come to a cell before the cell needs the exact test, metres.
pub const MARGIN_M: f64 = 1e-6;
/// Finest cell, metres.
const MIN_CELL_M: f64 = 1.0;
/// Most cells along either axis.
const MAX_CELLS_PER_AXIS: usize = 512;
// Cell indices are stored as u16 ([`EdgeCells`]).
const _: () = assert!(MAX_CELLS_PER_AXIS <= u16::MAX as usize);
/// Cells along each side of a tile (a power of two).
pub const TILE_CELLS: usize = 8;
const TILE_SHIFT: u32 = TILE_CELLS.trailing_zeros();

/// Most cells under all polygons' bounding boxes together (≈ 16 polygons each covering the whole grid, at most
/// ~34 MB of items once every tile is built, plus 32 bytes a boundary item and each tile's near edges; real maps
/// need ~10⁵); above it the map is served by the exact tests.
pub const MAX_CELL_VISITS: usize = 1 << 22;

/// An item is `entry << ITEM_SHIFT | flags`: the boundary flag and the entry's layer group, so that a query reads
/// neither the map entry nor its polygon for the items it does not test.
const BOUNDARY_BIT: u32 = 1;
const LANE_BIT: u32 = 2;
const DRIVABLE_BIT: u32 = 4;
const ITEM_SHIFT: u32 = 3;

/// Most near edges a boundary cell keeps for its local test (a cell usually has one to three); a cell that more
/// edges come near keeps the exact test.
const MAX_NEAR_EDGES_PER_CELL: usize = 8;
/// Most near edges a tile keeps in all (≈ 200 kB); past them its further boundary cells keep the exact test, so a
/// tile's size stays that of its items plus this, whatever the polygons.
const MAX_NEAR_EDGES_PER_TILE: usize = 4096;

/// Where a boundary cell's reference point may lie, in cell units from its lower-left corner, in the order tried.
const REFERENCE_SPOTS: [(f64, f64); 9] = [
    (0.5, 0.5),
    (0.25, 0.25),
    (0.75, 0.75),
    (0.25, 0.75),
    (0.75, 0.25),
    (0.5, 0.2),
    (0.5, 0.8),
    (0.2, 0.5),
    (0.8, 0.5),
];

/// One tile's cells: cell `c` (row-major within the tile) lists `items[cell_start[c] .. cell_start[c + 1]]`, each
/// `entry << ITEM_SHIFT | flags` (boundary, lane, drivable), in entry order; its boundary items' local tests are, in the same order,
/// `tests[test_start[c] ..]`.
#[derive(Clone, Debug)]
struct Tile {
    cell_start: [u32; TILE_CELLS * TILE_CELLS + 1],
    items: Vec<u32>,
    test_start: [u32; TILE_CELLS * TILE_CELLS + 1],
    tests: Vec<LocalTest>,
    /// The near edges of every boundary item, item after item.
    edges: Vec<NearEdge>,
    /// Bit `c` set: cell `c` lies wholly inside some drivable-layer polygon (it lists one that is not a boundary
    /// item), so every point of it is on drivable ground.
    drivable_inside: u64,
}
const _: () = assert!(TILE_CELLS * TILE_CELLS <= u64::BITS as usize);

impl Tile {
    /// Cell `cell`'s candidates, in entry order.
    #[inline]
    fn candidates(&self, cell: usize) -> impl Iterator<Item = Candidate<'_>> {
        let (s, t) = (self.cell_start[cell] as usize, self.cell_start[cell + 1] as usize);
        let mut next_test = self.test_start[cell] as usize;
        self.items[s..t].iter().map(move |&it| {
            let local = (it & BOUNDARY_BIT != 0).then(|| {
                let test = &self.tests[next_test];
                next_test += 1;
                (test, &self.edges[test.start as usize..test.end as usize])
            });
            Candidate {
                entry: (it >> ITEM_SHIFT) as usize,
                is_lane: it & LANE_BIT != 0,
                is_drivable: it & DRIVABLE_BIT != 0,
                local,
            }
        })
    }
}

/// The test of one polygon in one of its boundary cells: the edges that come near the cell
/// (`edges[start..end]` of the tile) and a reference point of the cell far from all of them, with its answer.
#[derive(Clone, Copy, Debug, Default)]
struct LocalTest {
    start: u32,
    end: u32,
    reference: Point,
    reference_inside: bool,
    /// No point of the cell was found far enough from the edges to serve as the reference: the exact test.
    exact: bool,
    /// Every point the cell serves lies inside the polygon's bounding box (the cell, grown by a margin above the
    /// rounding of the cell look-up, lies within it), so the query skips that check.
    within_aabb: bool,
}

/// An edge a → b near a boundary cell, with the tolerance below which a point is too close to its line for the
/// local test (`2 · MARGIN_M · |b − a|`, in the units of [`orient`]) and the side of the cell's reference point.
#[derive(Clone, Copy, Debug)]
struct NearEdge {
    a: Point,
    b: Point,
    tol: f64,
    reference_left: bool,
}

/// A polygon that may contain a query point, as [`AreaGrid::for_each_candidate`] hands it out.
///
/// In a boundary cell the answer comes from the cell's reference point r, whose answer was computed by the exact
/// test when the tile was built: p is inside exactly when r is and the segment r → p crosses the polygon's edges an
/// even number of times. Only edges near the cell can cross it (no other edge comes within [`MARGIN_M`] of the
/// cell). The test is used when p lies at least 2 · `MARGIN_M` from every near edge's line (r does by
/// construction); then every decision it makes is clear of rounding, and it gives the exact test's answer, bit for
/// bit the same decision. A point closer than that, or outside the polygon's bounding box, gets the exact test
/// itself ([`Polygon::contains_point`](crate::geometry::Polygon::contains_point)).
#[derive(Clone, Copy, Debug)]
pub struct Candidate<'a> {
    /// Index of the entry in the map.
    pub entry: usize,
    /// The entry's layer is a lane group one ([`MapLayer::is_lane`](crate::drivable_map::MapLayer::is_lane)).
    pub is_lane: bool,
    /// The entry's layer is a drivable one ([`MapLayer::is_drivable`](crate::drivable_map::MapLayer::is_drivable)).
    pub is_drivable: bool,
    /// `None` when the polygon certainly contains the point.
    local: Option<(&'a LocalTest, &'a [NearEdge])>,
}

impl Candidate<'_> {
    /// Whether the polygon strictly contains `p`, the point this candidate was found for.
    #[inline]
    pub fn contains(&self, map: &DrivableMap, p: &Point) -> bool {
        let Some((test, edges)) = self.local else { return true };
        if test.exact || !(test.within_aabb || map.entries[self.entry].polygon.aabb().contains_point(p)) {
            return map.entries[self.entry].polygon.contains_point(p);
        }
        let r = &test.reference;
        let mut inside = test.reference_inside;
        for e in edges {
            let side = orient(&e.a, &e.b, p);
            // Too close to the edge's line (or not finite): the exact test decides.
            if !(side.abs() >= e.tol) {
                return map.entries[self.entry].polygon.contains_point(p);
            }
            // r and p on opposite sides of the edge's line, and the edge's ends on opposite sides of the line r p
            // (an end on that line counted on its left, the same for both edges that share it): a crossing.
            if (side > 0.0) != e.reference_left && (orient(r, p, &e.a) >= 0.0) != (orient(r, p, &e.b) >= 0.0) {
                inside = !inside;
            }
        }
        inside
    }
}

/// A point of a tile whose answer for one polygon is known, and its cell.
#[derive(Clone, Copy, Debug)]
struct Sample {
    point: Point,
    inside: bool,
    row: usize,
    col: usize,
}

/// Most distinct edges [`chained_answer`] looks at (more: the exact test).
const MAX_CHAIN_EDGES: usize = 32;

/// The polygon's answer at `p` from the known answer at `from`, or `None` when it cannot be decided this way.
///
/// Both points lie in the rectangle of the tile's cells `(row0, row1, col0, col1)` (tile-local, inclusive), and so
/// does the segment between them: only the edges near those cells can cross it (`near`, `near_start`: the
/// polygon's near edges of each cell of the tile, as edge indices into `ring`). The answer flips at each edge the
/// segment crosses, decided as [`Candidate::contains`] decides it: both points must lie at least 2 · `MARGIN_M`
/// from each such edge's line (else `None`), and an edge's end on the segment's line counts on its left, the same
/// for both edges that share it.
fn chained_answer(
    from: &Sample,
    p: &Point,
    ring: &[Point],
    near: &[(u8, u32)],
    near_start: &[u32; TILE_CELLS * TILE_CELLS + 1],
    (row0, row1, col0, col1): (usize, usize, usize, usize),
) -> Option<bool> {
    let mut ids = [0u32; MAX_CHAIN_EDGES];
    let mut count = 0;
    for row in row0..=row1 {
        let (first, last) = (row * TILE_CELLS + col0, row * TILE_CELLS + col1);
        for &(_, k) in &near[near_start[first] as usize..near_start[last + 1] as usize] {
            if !ids[..count].contains(&k) {
                if count == MAX_CHAIN_EDGES {
                    return None;
                }
                ids[count] = k;
                count += 1;
            }
        }
    }
    let r = &from.point;
    let mut inside = from.inside;
    for &k in &ids[..count] {
        let k = k as usize;
        let (a, b) = (&ring[k], &ring[next_index(k, ring.len())]);
        let tol = 2.0 * MARGIN_M * (b - a).norm();
        let (side_p, side_r) = (orient(a, b, p), orient(a, b, r));
        if !(side_p.abs() >= tol && side_r.abs() >= tol) {
            return None;
        }
        if (side_p > 0.0) != (side_r > 0.0) && (orient(r, p, a) >= 0.0) != (orient(r, p, b) >= 0.0) {
            inside = !inside;
        }
    }
    Some(inside)
}

/// Cells `[lo, hi]` (inclusive) of one axis.
type CellSpan = (usize, usize);

/// The grid of one drivable map.
#[derive(Clone, Debug, Default)]
pub struct AreaGrid {
    origin: Point,
    cell_m: f64,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    /// Tiles along x.
    tiles_x: usize,
    /// Per entry: the cells under its bounding box (x span, y span), margin included.
    spans: Vec<(CellSpan, CellSpan)>,
    /// Row-major, built on first use.
    tiles: Vec<OnceLock<Box<Tile>>>,
    /// Per entry, made by the first tile that meets its bounding box: the cells under each edge's bounding box
    /// (margin included), so a tile passes over the edges that miss it with integer compares.
    edge_cells: Vec<OnceLock<Box<[EdgeCells]>>>,
}

/// The cells under one edge's bounding box (margin included): rows `r0 ..= r1`, columns `c0 ..= c1` (both below
/// [`MAX_CELLS_PER_AXIS`]).
#[derive(Clone, Copy, Debug)]
struct EdgeCells {
    r0: u16,
    r1: u16,
    c0: u16,
    c1: u16,
}

impl AreaGrid {
    /// Makes the grid of `map` (entries are referred to by their index in `map.entries`; tiles are classified on
    /// first use), or `None` when the map is one the grid does not serve (a non-finite extent, more than
    /// [`MAX_CELL_VISITS`] cells under the polygons' bounding boxes): callers then use the exact tests, so time and
    /// memory stay bounded on any map.
    pub fn build(map: &DrivableMap) -> Option<AreaGrid> {
        let mut union: Option<Aabb> = None;
        for e in &map.entries {
            let a = *e.polygon.aabb();
            union = Some(match union {
                None => a,
                Some(u) => Aabb {
                    min: Point::new(u.min.x.min(a.min.x), u.min.y.min(a.min.y)),
                    max: Point::new(u.max.x.max(a.max.x), u.max.y.max(a.max.y)),
                },
            });
        }
        // No polygons: the empty grid is exact (no point is inside anything).
        let Some(union) = union else { return Some(AreaGrid::default()) };
        let extent = (union.max.x - union.min.x).max(union.max.y - union.min.y);
        if !extent.is_finite() || map.entries.len() >= (u32::MAX >> ITEM_SHIFT) as usize {
            return None;
        }
        let cell_m = MIN_CELL_M.max(extent / (MAX_CELLS_PER_AXIS - 2) as f64);
        let inv_cell = 1.0 / cell_m;
        let nx = (((union.max.x - union.min.x) * inv_cell).floor() as usize + 2).min(MAX_CELLS_PER_AXIS);
        let ny = (((union.max.y - union.min.y) * inv_cell).floor() as usize + 2).min(MAX_CELLS_PER_AXIS);
        let tiles_x = nx.div_ceil(TILE_CELLS);
        let tiles_y = ny.div_ceil(TILE_CELLS);
        let mut grid = AreaGrid {
            origin: union.min,
            cell_m,
            inv_cell,
            nx,
            ny,
            tiles_x,
            spans: Vec::with_capacity(map.entries.len()),
            tiles: Vec::new(),
            edge_cells: Vec::new(),
        };
        // Cells under each polygon's bounding box: the most (cell, polygon) pairs the tiles can list.
        let mut visits = 0usize;
        for e in &map.entries {
            let pa = e.polygon.aabb();
            let ((gx0, gy0), (gx1, gy1)) = (grid.to_grid(&pa.min), grid.to_grid(&pa.max));
            let span = (grid.cell_range(gx0, gx1, nx), grid.cell_range(gy0, gy1, ny));
            visits += (span.0 .1 - span.0 .0 + 1) * (span.1 .1 - span.1 .0 + 1);
            grid.spans.push(span);
        }
        if visits > MAX_CELL_VISITS {
            return None;
        }
        grid.tiles = (0..tiles_x * tiles_y).map(|_| OnceLock::new()).collect();
        grid.edge_cells = (0..map.entries.len()).map(|_| OnceLock::new()).collect();
        Some(grid)
    }

    fn to_grid(&self, p: &Point) -> (f64, f64) {
        ((p.x - self.origin.x) * self.inv_cell, (p.y - self.origin.y) * self.inv_cell)
    }

    /// Cells `[a, b]` meeting `[lo − margin, hi + margin]` (grid units), clamped to `0 .. n` (`as usize` truncates,
    /// which is floor for the non-negative values left after `max(0)`, and avoids a libm call on baseline x86-64).
    fn cell_range(&self, lo: f64, hi: f64, n: usize) -> CellSpan {
        let margin = MARGIN_M * self.inv_cell;
        let a = (lo - margin).max(0.0) as usize;
        let b = ((hi + margin).max(0.0) as usize).min(n - 1);
        (a.min(n - 1), b)
    }

    /// Classifies the cells of tile (`tx`, `ty`) for every polygon whose bounding box meets it.
    fn build_tile(&self, map: &DrivableMap, tx: usize, ty: usize) -> Tile {
        let (cx0, cy0) = (tx * TILE_CELLS, ty * TILE_CELLS);
        let (cx1, cy1) = ((cx0 + TILE_CELLS).min(self.nx) - 1, (cy0 + TILE_CELLS).min(self.ny) - 1);
        let margin = MARGIN_M * self.inv_cell;
        // (cell within the tile, item, local test of a boundary item), pushed in entry order.
        let mut pairs: Vec<(u8, u32, Option<LocalTest>)> = Vec::new();
        let mut edges: Vec<NearEdge> = Vec::new();
        // Per polygon: (cell within the tile, edge index) for every edge that comes near the cell.
        let mut near: Vec<(u8, u32)> = Vec::new();
        for (ei, (e, &((px0, px1), (py0, py1)))) in map.entries.iter().zip(&self.spans).enumerate() {
            // The polygon's cells inside this tile.
            let (ix0, ix1, iy0, iy1) = (px0.max(cx0), px1.min(cx1), py0.max(cy0), py1.min(cy1));
            if ix0 > ix1 || iy0 > iy1 {
                continue;
            }
            let mut boundary = [false; TILE_CELLS * TILE_CELLS];
            near.clear();
            let ring = e.polygon.ring();
            let cells = self.edge_cells[ei].get_or_init(|| self.edge_cells_of(ring));
            for (k, c) in cells.iter().enumerate() {
                let (r0, r1) = (c.r0 as usize, c.r1 as usize);
                if r1 < iy0 || r0 > iy1 || (c.c1 as usize) < ix0 || c.c0 as usize > ix1 {
                    continue;
                }
                let (a, b) = (&ring[k], &ring[next_index(k, ring.len())]);
                let (ax, ay) = self.to_grid(a);
                let (bx, by) = self.to_grid(b);
                let (ylo, yhi) = (ay.min(by), ay.max(by));
                for row in r0.max(iy0)..=r1.min(iy1) {
                    // The segment's x-range within the row's band (inflated by the margin).
                    let band_lo = (row as f64 - margin).max(ylo);
                    let band_hi = (row as f64 + 1.0 + margin).min(yhi);
                    // Edges spanning less than a cell in y: their whole x-range (a division by a small Δy would
                    // amplify rounding); otherwise the interpolated range, accurate to ~1e-10 cells.
                    let (xlo, xhi) = if (by - ay).abs() < 1.0 {
                        (ax.min(bx), ax.max(bx))
                    } else {
                        let x_at = |y: f64| ax + ((y - ay) / (by - ay)).clamp(0.0, 1.0) * (bx - ax);
                        let (p, q) = (x_at(band_lo), x_at(band_hi));
                        (p.min(q), p.max(q))
                    };
                    let (c0, c1) = self.cell_range(xlo - margin, xhi + margin, self.nx);
                    for col in c0.max(ix0)..=c1.min(ix1) {
                        let local = (row - cy0) * TILE_CELLS + (col - cx0);
                        boundary[local] = true;
                        near.push((local as u8, k as u32));
                    }
                }
            }
            // Each cell's near edges together, in ring order; cell c's are near[near_start[c] .. near_start[c + 1]].
            near.sort_unstable();
            let mut near_start = [0u32; TILE_CELLS * TILE_CELLS + 1];
            for &(c, _) in &near {
                near_start[c as usize + 1] += 1;
            }
            for i in 0..TILE_CELLS * TILE_CELLS {
                near_start[i + 1] += near_start[i];
            }
            // The polygon's answer at each sample point (a run's centre, a boundary cell's reference), in row-major
            // order: from the previous sample of the row, or for a row's first from the previous row's first, by
            // the parity of the edges crossed between them (`chained_answer`); the exact test where
            // that cannot decide.
            let (mut previous, mut row_first): (Option<Sample>, Option<Sample>) = (None, None);
            let mut answer = |p: Point, row: usize, col: usize| {
                let anchor = previous.filter(|q| q.row == row).or(row_first.filter(|a| a.row + 1 == row));
                let inside = anchor
                    .and_then(|a| {
                        let cells =
                            (a.row.min(row) - cy0, a.row.max(row) - cy0, a.col.min(col) - cx0, a.col.max(col) - cx0);
                        chained_answer(&a, &p, ring, &near, &near_start, cells)
                    })
                    .unwrap_or_else(|| e.polygon.contains_point(&p));
                let sample = Sample { point: p, inside, row, col };
                if previous.is_none_or(|q| q.row != row) {
                    row_first = Some(sample);
                }
                previous = Some(sample);
                inside
            };
            let layer_bits =
                if e.layer.is_lane() { LANE_BIT } else { 0 } | if e.layer.is_drivable() { DRIVABLE_BIT } else { 0 };
            let item = (ei as u32) << ITEM_SHIFT | layer_bits;
            let mut next_near = 0;
            for row in iy0..=iy1 {
                let local_row = (row - cy0) * TILE_CELLS;
                let mut col = ix0;
                while col <= ix1 {
                    let local = local_row + col - cx0;
                    if boundary[local] {
                        while near[next_near].0 < local as u8 {
                            next_near += 1;
                        }
                        let first = next_near;
                        while next_near < near.len() && near[next_near].0 == local as u8 {
                            next_near += 1;
                        }
                        let cell_edges = near[first..next_near].iter().map(|&(_, k)| {
                            let k = k as usize;
                            (ring[k], ring[next_index(k, ring.len())])
                        });
                        let test =
                            self.local_test(&e.polygon, row, col, cell_edges, &mut edges, |r| answer(*r, row, col));
                        pairs.push((local as u8, item | BOUNDARY_BIT, Some(test)));
                        col += 1;
                        continue;
                    }
                    let run_start = col;
                    while col <= ix1 && !boundary[local_row + col - cx0] {
                        col += 1;
                    }
                    let center = Point::new(
                        self.origin.x + (run_start as f64 + 0.5) * self.cell_m,
                        self.origin.y + (row as f64 + 0.5) * self.cell_m,
                    );
                    if answer(center, row, run_start) {
                        for c in run_start..col {
                            pairs.push(((local_row + c - cx0) as u8, item, None));
                        }
                    }
                }
            }
        }
        // Counting sort by cell, stable: each cell's items stay in entry order.
        let mut cell_start = [0u32; TILE_CELLS * TILE_CELLS + 1];
        let mut test_start = [0u32; TILE_CELLS * TILE_CELLS + 1];
        for &(c, _, test) in &pairs {
            cell_start[c as usize + 1] += 1;
            test_start[c as usize + 1] += u32::from(test.is_some());
        }
        for i in 0..TILE_CELLS * TILE_CELLS {
            cell_start[i + 1] += cell_start[i];
            test_start[i + 1] += test_start[i];
        }
        let mut drivable_inside = 0u64;
        for &(c, it, _) in &pairs {
            if it & (BOUNDARY_BIT | DRIVABLE_BIT) == DRIVABLE_BIT {
                drivable_inside |= 1 << c;
            }
        }
        let (mut fill, mut fill_test) = (cell_start, test_start);
        let mut items = vec![0u32; pairs.len()];
        let mut tests = vec![LocalTest::default(); test_start[TILE_CELLS * TILE_CELLS] as usize];
        for &(c, it, test) in &pairs {
            items[fill[c as usize] as usize] = it;
            fill[c as usize] += 1;
            if let Some(test) = test {
                tests[fill_test[c as usize] as usize] = test;
                fill_test[c as usize] += 1;
            }
        }
        Tile { cell_start, items, test_start, tests, edges, drivable_inside }
    }

    /// The cells under each edge's bounding box of the ring `ring` (edge k from vertex k to the next).
    fn edge_cells_of(&self, ring: &[Point]) -> Box<[EdgeCells]> {
        let n = ring.len();
        (0..n)
            .map(|k| {
                let (ax, ay) = self.to_grid(&ring[k]);
                let (bx, by) = self.to_grid(&ring[next_index(k, n)]);
                let (r0, r1) = self.cell_range(ay.min(by), ay.max(by), self.ny);
                let (c0, c1) = self.cell_range(ax.min(bx), ax.max(bx), self.nx);
                // Below MAX_CELLS_PER_AXIS = 512 (cell_range clamps to the grid): a u16 holds them.
                EdgeCells { r0: r0 as u16, r1: r1 as u16, c0: c0 as u16, c1: c1 as u16 }
            })
            .collect()
    }

    /// The local test of `polygon` in cell (`row`, `col`), whose near edges are `cell_edges`; they are appended
    /// to `edges`. The reference is the first of a few points of the cell at least 2 · `MARGIN_M` from every near
    /// edge's line; with none, or more near edges than the cell or the tile keeps, the cell keeps the exact test.
    fn local_test(
        &self,
        polygon: &crate::geometry::Polygon,
        row: usize,
        col: usize,
        cell_edges: impl ExactSizeIterator<Item = (Point, Point)> + Clone,
        edges: &mut Vec<NearEdge>,
        answer: impl FnOnce(&Point) -> bool,
    ) -> LocalTest {
        let tol = |a: &Point, b: &Point| 2.0 * MARGIN_M * (b - a).norm();
        let clear = |r: &Point| cell_edges.clone().all(|(a, b)| orient(&a, &b, r).abs() >= tol(&a, &b));
        let at = |fx: f64, fy: f64| {
            Point::new(self.origin.x + (col as f64 + fx) * self.cell_m, self.origin.y + (row as f64 + fy) * self.cell_m)
        };
        let start = edges.len() as u32;
        let exact = LocalTest { start, end: start, exact: true, ..LocalTest::default() };
        if cell_edges.len() > MAX_NEAR_EDGES_PER_CELL || edges.len() + cell_edges.len() > MAX_NEAR_EDGES_PER_TILE {
            return exact;
        }
        let Some(reference) = REFERENCE_SPOTS.iter().map(|&(fx, fy)| at(fx, fy)).find(|r| clear(r)) else {
            return exact;
        };
        for (a, b) in cell_edges {
            edges.push(NearEdge { a, b, tol: tol(&a, &b), reference_left: orient(&a, &b, &reference) > 0.0 });
        }
        // The cell's points, as the look-up maps them (its rounding is far below the slack), inside the box.
        let (x0, y0) = (self.origin.x + col as f64 * self.cell_m, self.origin.y + row as f64 * self.cell_m);
        let (x1, y1) = (x0 + self.cell_m, y0 + self.cell_m);
        let slack = MARGIN_M + 1e-12 * (x0.abs() + y0.abs() + self.cell_m * MAX_CELLS_PER_AXIS as f64);
        let pa = polygon.aabb();
        let within_aabb =
            x0 - slack >= pa.min.x && x1 + slack <= pa.max.x && y0 - slack >= pa.min.y && y1 + slack <= pa.max.y;
        LocalTest {
            start,
            end: edges.len() as u32,
            reference,
            reference_inside: answer(&reference),
            exact: false,
            within_aabb,
        }
    }

    /// Calls `f(entry index)` for every entry of `map` whose polygon strictly contains `p`, in entry order.
    /// `map` must be the map the grid was built from.
    #[inline]
    pub fn for_each_containing(&self, map: &DrivableMap, p: &Point, mut f: impl FnMut(usize)) {
        self.for_each_candidate(map, p, |c| {
            if c.contains(map, p) {
                f(c.entry);
            }
        });
    }

    /// Calls `f(candidate)` for every entry of `map` whose polygon may strictly contain `p`, in entry order: a
    /// candidate contains `p` exactly when [`Candidate::contains`] says so (certain ones without a test; the caller
    /// tests only those it still cares about, each as `Polygon::contains_point` would decide); no other entry
    /// contains it. `map` must be the map the grid was built from.
    #[inline]
    pub fn for_each_candidate<'a>(&'a self, map: &DrivableMap, p: &Point, mut f: impl FnMut(Candidate<'a>)) {
        if let Some((tile, cell)) = self.cell_of(map, p) {
            tile.candidates(cell).for_each(&mut f);
        }
    }

    /// Whether some drivable-layer polygon of `map` strictly contains `p`: what testing the drivable candidates
    /// of [`AreaGrid::for_each_candidate`] says, with no test at all where `p`'s cell lies wholly inside one.
    #[inline]
    pub fn in_drivable(&self, map: &DrivableMap, p: &Point) -> bool {
        let Some((tile, cell)) = self.cell_of(map, p) else { return false };
        tile.drivable_inside >> cell & 1 == 1 || tile.candidates(cell).any(|c| c.is_drivable && c.contains(map, p))
    }

    /// Whether some candidate for `p` that `wanted` keeps strictly contains it (the wanted candidates tested in
    /// entry order until one does).
    #[inline]
    pub fn any_containing(&self, map: &DrivableMap, p: &Point, wanted: impl Fn(&Candidate) -> bool) -> bool {
        let Some((tile, cell)) = self.cell_of(map, p) else { return false };
        tile.candidates(cell).any(|c| wanted(&c) && c.contains(map, p))
    }

    /// The tile (built on first use) and tile-local cell of `p`; `None` outside the grid (or NaN), which is
    /// outside every polygon.
    #[inline]
    fn cell_of(&self, map: &DrivableMap, p: &Point) -> Option<(&Tile, usize)> {
        let (gx, gy) = self.to_grid(p);
        if !(gx >= 0.0 && gy >= 0.0 && gx < self.nx as f64 && gy < self.ny as f64) {
            return None;
        }
        let (cx, cy) = (gx as usize, gy as usize);
        let (tx, ty) = (cx >> TILE_SHIFT, cy >> TILE_SHIFT);
        let tile = self.tiles[ty * self.tiles_x + tx].get_or_init(|| Box::new(self.build_tile(map, tx, ty)));
        Some((tile, (cy - (ty << TILE_SHIFT)) * TILE_CELLS + (cx - (tx << TILE_SHIFT))))
    }

    /// Cells, and (cell, polygon) pairs listed by the tiles built so far, for benchmarks and tests.
    pub fn size(&self) -> (usize, usize) {
        let items = self.tiles.iter().filter_map(OnceLock::get).map(|t| t.items.len()).sum();
        (self.nx * self.ny, items)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drivable_map::{DrivableEntry, MapLayer};
    use crate::geometry::Polygon;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Lane-like strips at UTM-scale coordinates, at random angles, plus a star polygon.
    fn map(seed: &mut u64) -> DrivableMap {
        let (ox, oy) = (664_000.0 + lcg(seed) * 1e3, 3_997_000.0 + lcg(seed) * 1e3);
        let mut entries = Vec::new();
        for k in 0..12 {
            let h = lcg(seed) * 6.3;
            let (c, s) = (h.cos(), h.sin());
            let (x0, y0) = (ox + lcg(seed) * 60.0, oy + lcg(seed) * 60.0);
            let len = 20.0 + lcg(seed) * 80.0;
            let width = 3.0 + lcg(seed) * 1.0;
            let mut ring = Vec::new();
            for i in 0..=20 {
                let t = len * i as f64 / 20.0;
                ring.push(Point::new(x0 + t * c - width / 2.0 * s, y0 + t * s + width / 2.0 * c));
            }
            for i in (0..=20).rev() {
                let t = len * i as f64 / 20.0;
                ring.push(Point::new(x0 + t * c + width / 2.0 * s, y0 + t * s - width / 2.0 * c));
            }
            let layer = [MapLayer::Roadblock, MapLayer::Lane, MapLayer::LaneConnector, MapLayer::CarparkArea][k % 4];
            entries.push(DrivableEntry {
                token: format!("e{k}"),
                layer,
                polygon: Polygon::new(ring).unwrap(),
                lane: None,
            });
        }
        let star: Vec<Point> = (0..40)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 40.0;
                let r = if i % 2 == 0 { 30.0 } else { 8.0 };
                Point::new(ox + 30.0 + r * a.cos(), oy + 30.0 + r * a.sin())
            })
            .collect();
        entries.push(DrivableEntry {
            token: "star".into(),
            layer: MapLayer::Intersection,
            polygon: Polygon::new(star).unwrap(),
            lane: None,
        });
        DrivableMap::new(entries)
    }

    fn exact(map: &DrivableMap, p: &Point) -> Vec<usize> {
        (0..map.entries.len()).filter(|&i| map.entries[i].polygon.contains_point(p)).collect()
    }

    /// The entries containing `p` through the grid; every candidate's layer flags checked against its entry.
    fn gridded(grid: &AreaGrid, map: &DrivableMap, p: &Point) -> Vec<usize> {
        let mut v = Vec::new();
        grid.for_each_candidate(map, p, |c| {
            let layer = map.entries[c.entry].layer;
            assert_eq!((c.is_lane, c.is_drivable), (layer.is_lane(), layer.is_drivable()), "entry {}", c.entry);
            if c.contains(map, p) {
                v.push(c.entry);
            }
        });
        let mut through_containing = Vec::new();
        grid.for_each_containing(map, p, |e| through_containing.push(e));
        assert_eq!(v, through_containing);
        // The layer queries (drivable: through the cells wholly inside a drivable polygon where it can).
        let holds = |f: fn(MapLayer) -> bool| v.iter().any(|&e| f(map.entries[e].layer));
        assert_eq!(grid.in_drivable(map, p), holds(MapLayer::is_drivable), "{p:?}");
        assert_eq!(grid.any_containing(map, p, |c| c.is_lane), holds(MapLayer::is_lane), "{p:?}");
        v
    }

    #[test]
    fn answers_equal_the_exact_test_everywhere_including_on_edges_and_vertices() {
        let mut seed = 17u64;
        for _ in 0..5 {
            let m = map(&mut seed);
            let grid = AreaGrid::build(&m).expect("a small map gets a grid");
            // Nothing is classified before the first query.
            assert_eq!(grid.size().1, 0);
            let u = m.entries.iter().fold(*m.entries[0].polygon.aabb(), |u, e| {
                let a = e.polygon.aabb();
                Aabb {
                    min: Point::new(u.min.x.min(a.min.x), u.min.y.min(a.min.y)),
                    max: Point::new(u.max.x.max(a.max.x), u.max.y.max(a.max.y)),
                }
            });
            // Random points over (and around) the map.
            for _ in 0..20_000 {
                let p = Point::new(
                    u.min.x - 5.0 + lcg(&mut seed) * (u.max.x - u.min.x + 10.0),
                    u.min.y - 5.0 + lcg(&mut seed) * (u.max.y - u.min.y + 10.0),
                );
                assert_eq!(gridded(&grid, &m, &p), exact(&m, &p), "{p:?}");
            }
            // Vertices, points along the edges and a hair off them on every side, at and beside the vertices'
            // heights (where the ray of a boundary cell's local test meets an edge's end).
            for e in &m.entries {
                for (a, b) in e.polygon.edges() {
                    for t in [0.0, 0.13, 0.5, 0.91] {
                        let q = Point::new(a.x + t * (b.x - a.x), a.y + t * (b.y - a.y));
                        for (dx, dy) in
                            [(0.0, 0.0), (1e-9, 0.0), (-1e-9, 0.0), (0.0, 1e-7), (0.0, -1e-7), (3e-7, -2e-7)]
                        {
                            let p = Point::new(q.x + dx, q.y + dy);
                            assert_eq!(gridded(&grid, &m, &p), exact(&m, &p), "{p:?}");
                        }
                    }
                    // Left of a vertex at its height, across several cells.
                    for dx in [0.3, 1.0, 2.7, 6.1] {
                        let p = Point::new(a.x - dx, a.y);
                        assert_eq!(gridded(&grid, &m, &p), exact(&m, &p), "{p:?}");
                    }
                }
            }
            // Points on the grid's cell lines (where a point's cell is decided by the rounding of its grid
            // coordinates).
            for _ in 0..5_000 {
                let i = (lcg(&mut seed) * grid.nx as f64).floor();
                let j = (lcg(&mut seed) * grid.ny as f64).floor();
                let on_x =
                    Point::new(grid.origin.x + i * grid.cell_m, grid.origin.y + (j + lcg(&mut seed)) * grid.cell_m);
                let on_y =
                    Point::new(grid.origin.x + (i + lcg(&mut seed)) * grid.cell_m, grid.origin.y + j * grid.cell_m);
                for p in [on_x, on_y] {
                    assert_eq!(gridded(&grid, &m, &p), exact(&m, &p), "{p:?}");
                }
            }
            let nan = Point::new(f64::NAN, 0.0);
            assert!(gridded(&grid, &m, &nan).is_empty());
            let (cells, items) = grid.size();
            assert!(cells > 0 && items > 0);
        }
    }

    /// Queries at every cell's centre and at each of the local test's reference spots, against the exact test:
    /// a run's or a reference point's stored answer that differs from the exact test's shows at one of them.
    fn assert_every_cell_answers_exactly(grid: &AreaGrid, m: &DrivableMap) {
        for row in 0..grid.ny {
            for col in 0..grid.nx {
                for (fx, fy) in REFERENCE_SPOTS {
                    let p = Point::new(
                        grid.origin.x + (col as f64 + fx) * grid.cell_m,
                        grid.origin.y + (row as f64 + fy) * grid.cell_m,
                    );
                    assert_eq!(gridded(grid, m, &p), exact(m, &p), "cell ({row}, {col}) at {p:?}");
                }
            }
        }
    }

    #[test]
    fn stored_answers_of_runs_and_reference_points_are_the_exact_tests() {
        // A V whose bottom vertex lies on the line between two cells' centres (y = 5.5, both cells boundary ones
        // with their reference at the centre): the answer chained from one to the other passes through the vertex.
        let entry = |layer, ring: Vec<(f64, f64)>| DrivableEntry {
            token: String::new(),
            layer,
            polygon: Polygon::new(ring.into_iter().map(|(x, y)| Point::new(x, y)).collect()).unwrap(),
            lane: None,
        };
        let v_map = DrivableMap::new(vec![
            entry(MapLayer::Roadblock, vec![(0.0, 0.0), (40.0, 0.0), (40.0, 40.0), (0.0, 40.0)]),
            entry(MapLayer::Lane, vec![(10.8, 5.5), (13.8, 9.5), (7.8, 10.5)]),
            entry(MapLayer::Lane, vec![(20.8, 5.5), (17.8, 10.5), (23.8, 9.5)]),
            entry(MapLayer::Lane, vec![(30.3, 20.5), (36.3, 20.5), (33.3, 30.5)]),
        ]);
        let grid = AreaGrid::build(&v_map).unwrap();
        assert_eq!(grid.cell_m, 1.0);
        assert_every_cell_answers_exactly(&grid, &v_map);
        let mut seed = 5u64;
        for _ in 0..2 {
            let m = map(&mut seed);
            let grid = AreaGrid::build(&m).unwrap();
            assert_every_cell_answers_exactly(&grid, &m);
        }
    }

    #[test]
    fn only_the_tiles_queried_are_classified_and_in_any_order_they_list_the_same() {
        let mut seed = 5u64;
        let m = map(&mut seed);
        let (a, b) = (AreaGrid::build(&m).unwrap(), AreaGrid::build(&m).unwrap());
        let c = m.entries[0].polygon.ring()[0];
        let points: Vec<Point> = (0..200)
            .map(|i| Point::new(c.x + (i % 20) as f64 * 0.7 - 7.0, c.y + (i / 20) as f64 * 0.7 - 3.5))
            .collect();
        for p in &points {
            gridded(&a, &m, p);
        }
        for p in points.iter().rev() {
            gridded(&b, &m, p);
        }
        let built: Vec<usize> = (0..a.tiles.len()).filter(|&i| a.tiles[i].get().is_some()).collect();
        // A 14 m × 7 m patch meets a handful of 8 m tiles out of the map's many.
        assert!(!built.is_empty() && built.len() <= 9 && built.len() * 4 < a.tiles.len(), "{built:?}");
        for &i in &built {
            let (ta, tb) = (a.tiles[i].get().unwrap(), b.tiles[i].get().expect("the same tiles are built"));
            assert_eq!((ta.cell_start, &ta.items), (tb.cell_start, &tb.items));
        }
    }

    #[test]
    fn a_map_too_big_for_the_budget_gets_no_grid_and_its_map_answers_exactly() {
        // 20 squares of 500 m, each over the whole grid: 20 × 512² cells > MAX_CELL_VISITS.
        let entries: Vec<DrivableEntry> = (0..20)
            .map(|i| {
                let o = i as f64 * 0.01;
                let ring = vec![
                    Point::new(o, 0.0),
                    Point::new(o + 500.0, 0.0),
                    Point::new(o + 500.0, 500.0),
                    Point::new(o, 500.0),
                ];
                DrivableEntry {
                    token: format!("r{i}"),
                    layer: MapLayer::Roadblock,
                    polygon: Polygon::new(ring).unwrap(),
                    lane: None,
                }
            })
            .collect();
        let m = DrivableMap::new(entries);
        assert!(AreaGrid::build(&m).is_none());
        for _ in 0..5 {
            assert!(m.grid_for_rollout().is_none());
        }
    }

    /// Cells that more edges come near than a local test keeps (a fan of spikes meeting near one point), and a tile
    /// that more near edges than it keeps meet (hundreds of small squares): those cells keep the exact test, the
    /// tile's near edges stay within their bound, and every answer is still the exact test's.
    #[test]
    fn crowded_cells_and_tiles_keep_the_exact_test_and_their_bound() {
        let mut seed = 23u64;
        let entry = |token: String, ring: Vec<Point>| DrivableEntry {
            token,
            layer: MapLayer::Lane,
            polygon: Polygon::new(ring).unwrap(),
            lane: None,
        };
        let (ox, oy) = (664_010.0, 3_997_010.0);
        let fan: Vec<Point> = (0..120)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 120.0;
                let r = if i % 2 == 0 { 6.0 } else { 0.2 };
                Point::new(ox + r * a.cos(), oy + r * a.sin())
            })
            .collect();
        let mut entries = vec![entry("fan".into(), fan)];
        for k in 0..700 {
            let (x, y) = (ox - 20.0 + lcg(&mut seed) * 7.0, oy - 20.0 + lcg(&mut seed) * 7.0);
            let ring =
                vec![Point::new(x, y), Point::new(x + 0.9, y), Point::new(x + 0.9, y + 0.9), Point::new(x, y + 0.9)];
            entries.push(entry(format!("sq{k}"), ring));
        }
        let m = DrivableMap::new(entries);
        let grid = AreaGrid::build(&m).expect("a small map gets a grid");
        for (cx, cy) in [(ox, oy), (ox - 16.5, oy - 16.5)] {
            for _ in 0..20_000 {
                let p = Point::new(cx - 4.0 + lcg(&mut seed) * 8.0, cy - 4.0 + lcg(&mut seed) * 8.0);
                assert_eq!(gridded(&grid, &m, &p), exact(&m, &p), "{p:?}");
            }
        }
        let tiles: Vec<&Tile> = grid.tiles.iter().filter_map(|t| t.get().map(|b| &**b)).collect();
        assert!(tiles.iter().all(|t| t.edges.len() <= MAX_NEAR_EDGES_PER_TILE));
        assert!(tiles.iter().any(|t| t.tests.iter().any(|x| x.exact)), "some crowded cell kept the exact test");
    }

    #[test]
    fn an_empty_map_has_an_empty_grid() {
        let m = DrivableMap::default();
        let g = AreaGrid::build(&m).expect("the empty grid");
        assert!(gridded(&g, &m, &Point::new(0.0, 0.0)).is_empty());
    }
}
