//! A uniform grid over the plane for finding nearby pairs among many points.
//!
//! Points are binned into square cells and sorted by cell (column, then row), so the
//! cells a point must look at are two contiguous runs of the sorted list: the rest of
//! its own column from its cell to the row above, and the next column's three rows.
//! That half-neighbourhood visits every pair in the same or adjacent cells exactly
//! once. With a cell at least as large as the largest distance of interest, no pair
//! closer than that is missed. Building is a sort (no hashing, buffers reused); at a
//! bounded density the number of pairs visited grows linearly with the point count.

/// A uniform grid; rebuilt for each set of points, its buffers reused.
#[derive(Debug, Clone, Default)]
pub struct UniformGrid {
    /// `(cell key, point index)`, sorted.
    cells: Vec<(u64, usize)>,
    /// The cell of each point, by point index.
    cell_of_point: Vec<(i32, i32)>,
    /// Partners of one point, reused by [`UniformGrid::visit_pairs_from`].
    partners: Vec<usize>,
}

/// A pair position in the order [`UniformGrid::visit_pairs_from`] visits pairs:
/// `(i, j)` with `i < j`, lexicographic.
pub type PairCursor = (usize, usize);

/// What one bounded visit covered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Visit {
    /// Pairs visited.
    pub visited: usize,
    /// Where the next visit starts: the first pair not visited (`(0, 0)` after a
    /// complete one).
    pub next: PairCursor,
    /// Every near pair was visited.
    pub complete: bool,
}

/// An order-preserving key of cell `(column, row)`: sorting keys sorts by column, then
/// row. Coordinates beyond ±2³¹ cells saturate (absurd positions share the edge cells).
fn cell_key(col: i32, row: i32) -> u64 {
    let biased = |v: i32| u64::from(v.cast_unsigned() ^ 0x8000_0000);
    (biased(col) << 32) | biased(row)
}

/// The cell `(column, row)` a key was made from.
fn cell_of(key: u64) -> (i32, i32) {
    let unbiased = |v: u64| ((v as u32) ^ 0x8000_0000).cast_signed();
    (unbiased(key >> 32), unbiased(key))
}

impl UniformGrid {
    /// An empty grid.
    pub fn new() -> Self {
        Self::default()
    }

    /// Bins `points` (finite, m) into cells of side `cell_m` (> 0); point `i` is the
    /// `i`-th item.
    pub fn rebuild(&mut self, points: impl IntoIterator<Item = [f64; 2]>, cell_m: f64) {
        let inv_cell = 1.0 / cell_m;
        self.cell_of_point.clear();
        self.cell_of_point.extend(points.into_iter().map(|p| {
            // Float-to-int casts saturate.
            let col = (p[0] * inv_cell).floor() as i32;
            let row = (p[1] * inv_cell).floor() as i32;
            (col, row)
        }));
        self.cells.clear();
        self.cells.extend(
            self.cell_of_point
                .iter()
                .enumerate()
                .map(|(i, &(col, row))| (cell_key(col, row), i)),
        );
        self.cells.sort_unstable();
    }

    /// The runs of `cells` holding the points of the (up to 9) cells around `(col,
    /// row)`, each sorted by point index; calls `f` with each run.
    fn neighbour_runs(&self, (col, row): (i32, i32), mut f: impl FnMut(&[(u64, usize)])) {
        let cells = &self.cells;
        let mut seen = [u64::MAX; 9];
        let mut n = 0;
        for dc in [-1, 0, 1] {
            for dr in [-1, 0, 1] {
                let key = cell_key(col.saturating_add(dc), row.saturating_add(dr));
                // At the saturated edges two offsets name the same cell.
                if seen[..n].contains(&key) {
                    continue;
                }
                seen[n] = key;
                n += 1;
                let lo = cells.partition_point(|c| c.0 < key);
                let hi = lo + cells[lo..].partition_point(|c| c.0 == key);
                if lo < hi {
                    f(&cells[lo..hi]);
                }
            }
        }
    }

    /// The number of pairs of points in the same or adjacent cells (what a complete
    /// [`UniformGrid::visit_pairs_from`] visits), without visiting them: `O(n log n)`.
    pub fn near_pair_count(&self) -> usize {
        let mut count = 0;
        for (i, &cell) in self.cell_of_point.iter().enumerate() {
            self.neighbour_runs(cell, |run| {
                count += run.len() - run.partition_point(|c| c.1 <= i);
            });
        }
        count
    }

    /// Calls `f(i, j)` for pairs `i < j` of points in the same or adjacent cells, in
    /// lexicographic order of `(i, j)`, starting at the first pair at or after `from`
    /// and wrapping around to `(0, 0)`, until every pair was visited once, `budget`
    /// calls returned `true` (the pairs that cost something) or `max_visits` pairs were
    /// visited. Each visit that stops early visits at least `budget` pairs, so a pair
    /// that stays near is visited at least once every `⌈near pairs / budget⌉` calls
    /// that continue from the previous one's `next`. The cost is `O(n log n)` for
    /// finding the points plus the pairs visited (and sorting the partners of the
    /// points visited).
    pub fn visit_pairs_from(
        &mut self,
        from: PairCursor,
        budget: usize,
        max_visits: usize,
        mut f: impl FnMut(usize, usize) -> bool,
    ) -> Visit {
        let n = self.cell_of_point.len();
        let mut visit = Visit {
            visited: 0,
            next: (0, 0),
            complete: true,
        };
        let from = if from.0 < n { from } else { (0, 0) };
        let mut spent = 0;
        let mut partners = std::mem::take(&mut self.partners);
        // The pairs at or after `from`, then those before it.
        'visit: for wrapped in [false, true] {
            let points = if wrapped {
                0..(from.0 + 1).min(n)
            } else {
                from.0..n
            };
            for i in points {
                let at_from = i == from.0;
                let j_lo = if at_from && !wrapped { from.1 } else { 0 };
                let j_hi = if at_from && wrapped {
                    from.1
                } else {
                    usize::MAX
                };
                partners.clear();
                self.neighbour_runs(self.cell_of_point[i], |run| {
                    let first = run.partition_point(|c| c.1 <= i || c.1 < j_lo);
                    partners.extend(run[first..].iter().map(|c| c.1).filter(|&j| j < j_hi));
                });
                partners.sort_unstable();
                for &j in &partners {
                    if spent == budget || visit.visited == max_visits {
                        visit.next = (i, j);
                        visit.complete = false;
                        break 'visit;
                    }
                    spent += usize::from(f(i, j));
                    visit.visited += 1;
                }
            }
        }
        self.partners = partners;
        visit
    }

    /// Points binned.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// No point binned.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Calls `f(i, j)` once for every pair of points in the same or adjacent cells
    /// (including diagonals), `i` and `j` in no particular order.
    pub fn for_each_near_pair(&self, mut f: impl FnMut(usize, usize)) {
        let cells = &self.cells;
        let upper = |key: u64| cells.partition_point(|c| c.0 <= key);
        let lower = |key: u64| cells.partition_point(|c| c.0 < key);
        let mut k = 0;
        while k < cells.len() {
            let key = cells[k].0;
            let (col, row) = cell_of(key);
            let cell_end = upper(key);
            // Every point of this cell shares the same two runs: up to the row above in
            // its own column, and the next column's three rows.
            let same_column_end = upper(cell_key(col, row.saturating_add(1)));
            let next = col.saturating_add(1);
            let next_column = if next == col {
                0..0
            } else {
                lower(cell_key(next, row.saturating_sub(1)))
                    ..upper(cell_key(next, row.saturating_add(1)))
            };
            for a in k..cell_end {
                let i = cells[a].1;
                for c in &cells[a + 1..same_column_end] {
                    f(i, c.1);
                }
                for c in &cells[next_column.clone()] {
                    f(i, c.1);
                }
            }
            k = cell_end;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::collections::BTreeSet;

    #[test]
    fn cell_keys_sort_by_column_then_row_and_round_trip() {
        let cells = [
            (i32::MIN, 0),
            (-3, i32::MAX),
            (-3, -1),
            (-1, 5),
            (0, i32::MIN),
            (0, -1),
            (0, 0),
            (2, -7),
            (i32::MAX, i32::MAX),
        ];
        let mut sorted = cells;
        sorted.sort();
        let mut by_key = cells;
        by_key.sort_by_key(|&(c, r)| cell_key(c, r));
        assert_eq!(by_key, sorted);
        for (c, r) in cells {
            assert_eq!(cell_of(cell_key(c, r)), (c, r));
        }
    }

    #[test]
    fn every_pair_within_a_cell_is_visited_exactly_once() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut grid = UniformGrid::new();
        for (n, side, cell) in [(300, 20.0, 1.5), (50, 3.0, 2.0), (400, 60.0, 2.5)] {
            let points: Vec<[f64; 2]> = (0..n)
                .map(|_| [rng.random_range(-side..side), rng.random_range(-side..side)])
                .collect();
            grid.rebuild(points.iter().copied(), cell);
            let mut seen = Vec::new();
            grid.for_each_near_pair(|i, j| seen.push((i.min(j), i.max(j))));
            let unique: BTreeSet<_> = seen.iter().copied().collect();
            assert_eq!(unique.len(), seen.len(), "a pair was visited twice");
            for i in 0..n {
                for j in i + 1..n {
                    let (a, b) = (points[i], points[j]);
                    if (a[0] - b[0]).hypot(a[1] - b[1]) < cell {
                        assert!(unique.contains(&(i, j)), "missed ({i}, {j})");
                    }
                }
            }
            // Only pairs in adjacent cells are visited.
            for &(i, j) in &unique {
                let (a, b) = (points[i], points[j]);
                let cell_of = |p: [f64; 2]| ((p[0] / cell).floor(), (p[1] / cell).floor());
                let (ca, cb) = (cell_of(a), cell_of(b));
                assert!((ca.0 - cb.0).abs() <= 1.0 && (ca.1 - cb.1).abs() <= 1.0);
            }
        }
    }

    #[test]
    fn bounded_visits_take_turns_and_any_round_covers_every_near_pair() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut grid = UniformGrid::new();
        for (n, side, cell, budget) in [
            (300, 20.0, 1.5, 37),
            (60, 0.0, 1.0, 100),
            (80, 3.0, 2.0, 1),
            (40, 50.0, 1.0, 1000),
        ] {
            let points: Vec<[f64; 2]> = (0..n)
                .map(|_| {
                    if side == 0.0 {
                        [0.0, 0.0]
                    } else {
                        [rng.random_range(-side..side), rng.random_range(-side..side)]
                    }
                })
                .collect();
            grid.rebuild(points.iter().copied(), cell);
            let mut reference = BTreeSet::new();
            grid.for_each_near_pair(|i, j| {
                reference.insert((i.min(j), i.max(j)));
            });
            assert_eq!(grid.near_pair_count(), reference.len());
            // Bounded visits, each going on where the last stopped: every visit at most
            // `budget` distinct pairs, and any ⌈pairs / budget⌉ consecutive visits
            // together see every near pair.
            let visits_per_round = reference.len().div_ceil(budget).max(1);
            let mut cursor = (0, 0);
            for _round in 0..3 {
                let mut seen = Vec::new();
                for k in 0..visits_per_round {
                    let mut this = BTreeSet::new();
                    let visit = grid.visit_pairs_from(cursor, budget, usize::MAX, |i, j| {
                        assert!(this.insert((i, j)), "({i}, {j}) twice in one visit");
                        true
                    });
                    assert_eq!(visit.visited, this.len());
                    assert_eq!(visit.visited, budget.min(reference.len()), "visit {k}");
                    assert_eq!(visit.complete, reference.len() <= budget, "visit {k}");
                    seen.extend(this);
                    cursor = visit.next;
                }
                let unique: BTreeSet<_> = seen.iter().copied().collect();
                assert_eq!(unique, reference, "n = {n}, budget {budget}");
                assert!(seen.iter().all(|&(i, j)| i < j));
            }
        }
    }
}
