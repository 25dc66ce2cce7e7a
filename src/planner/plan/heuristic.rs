//! Cost-to-go lower bounds over the library graph, obstacles ignored (api/planner.md).
//!
//! A placed primitive `r` moves the final centre by exactly `a_r = ‖c_f − c_0‖` over the
//! goal's moved coordinates (rotations, translations and mirrors keep that norm), taking
//! `T_r` seconds. A node of primitive `q` whose final centre is `D` away from the goal's box
//! needs successors `r₁ r₂ …` (a path of the graph from `q`) with `Σ a_rᵢ ≥ D` (triangle
//! inequality), so its remaining duration is at least
//!
//! `G₁(q, D) = min over paths q → r₁ → … → r_k, k ≥ 1, Σ a ≥ D of Σ T_rᵢ`.
//!
//! The table holds `G₁(q, bδ)` on bins of width `δ`, computed backwards by the recurrence
//! `G₁(q, bδ) = min_r T_r + G(r, (b − k_r)δ)` with `k_r = ⌈a_r/δ⌉` (rounded up, so the
//! remainder is never overestimated), `G(r, ·) = 0` at or below 0 and `G₁` above (zero
//! displacements are relaxed to a fixed point within a bin). Since `G₁` is non-decreasing in
//! `D`, `G₁(q, ⌊D/δ⌋δ) ≤ G₁(q, D)`: admissible. Beyond the table (`D > Bδ`) the bound is
//! `G₁(q, Bδ) + max(0, D − Bδ − a_max)/v_max` (the prefix covering `Bδ` overshoots by at most
//! `a_max`; the rest moves at most `v_max`). A node is never a goal here (goal nodes are not
//! expanded), so one more step is always needed, and `G₁ = ∞` marks a dead end.

use super::PlanningLibrary;

/// Bins per largest displacement `a_max` (`δ ≈ a_max / BINS_PER_STEP`).
const BINS_PER_STEP: f64 = 32.0;
/// Most bins of one table.
const MAX_BINS: usize = 4096;
/// Most table entries (primitives × bins) of one table.
const MAX_ENTRIES: usize = 1 << 22;

/// The cost-to-go table of one library over one choice of goal coordinates.
#[derive(Debug, Clone)]
pub struct CostToGo {
    /// Bin width `δ` (0: no primitive moves the goal coordinates).
    step: f64,
    /// `B`: bins `0..=B`.
    bins: usize,
    /// The number of primitives (the table's row width).
    primitives: usize,
    /// `G₁(q, bδ)` at `b·n + q` (bin-major: the recursion reads the last few bins).
    table: Vec<f64>,
    a_max: f64,
    v_max: f64,
}

impl CostToGo {
    /// The table for the norm over the state coordinates `coords` (those the invariance
    /// moves among the goal's).
    pub fn new(lib: &PlanningLibrary, coords: &[usize]) -> CostToGo {
        let displacement: Vec<f64> = lib
            .primitives
            .iter()
            .map(|p| {
                let delta = p.final_set.center() - p.initial.center();
                coords
                    .iter()
                    .map(|&k| delta[k] * delta[k])
                    .sum::<f64>()
                    .sqrt()
            })
            .collect();
        let duration: Vec<f64> = lib.primitives.iter().map(|p| p.duration).collect();
        let successors: Vec<Vec<u32>> = (0..lib.primitives.len() as u32)
            .map(|q| lib.successors(q).iter().map(|s| s.0).collect())
            .collect();
        CostToGo::from_graph(&displacement, &duration, &successors)
    }

    /// The table of a graph: primitive `q` moves by `displacement[q]` in `duration[q]`
    /// (positive) seconds and is followed by `successors[q]`.
    pub fn from_graph(displacement: &[f64], duration: &[f64], successors: &[Vec<u32>]) -> CostToGo {
        let n = displacement.len();
        // Rounded up: the bounds stay below the true ones.
        let a: Vec<f64> = displacement.iter().map(|a| a * (1.0 + 1e-12)).collect();
        let a_max = a.iter().copied().fold(0.0, f64::max);
        let v_max = duration
            .iter()
            .zip(&a)
            .map(|(t, &a)| a / t)
            .fold(0.0, f64::max);
        let bins = if a_max > 0.0 {
            MAX_BINS.min(MAX_ENTRIES / n.max(1) - 1).max(1)
        } else {
            0
        };
        // Slightly wider than a_max/BINS_PER_STEP, so that the largest displacement takes
        // BINS_PER_STEP bins and not one more.
        let step = if a_max > 0.0 {
            a_max * (1.0 + 1e-9) / BINS_PER_STEP
        } else {
            0.0
        };
        let k: Vec<usize> = a
            .iter()
            .map(|&a| {
                if step > 0.0 {
                    (a / step * (1.0 + 1e-12)).ceil() as usize
                } else {
                    0
                }
            })
            .collect();
        let mut table = vec![f64::INFINITY; n * (bins + 1)];
        for b in 0..=bins {
            // Successors that move: their remainder lies in a smaller bin (or is 0).
            for q in 0..n {
                let mut best = f64::INFINITY;
                for &r in &successors[q] {
                    let r = r as usize;
                    if k[r] == 0 && b > 0 {
                        continue;
                    }
                    let rest = if b <= k[r] {
                        0.0
                    } else {
                        table[(b - k[r]) * n + r]
                    };
                    best = best.min(duration[r] + rest);
                }
                table[b * n + q] = best;
            }
            // Successors that do not move: a fixed point within the bin (durations are
            // positive, so at most n rounds change anything).
            if b > 0 && k.contains(&0) {
                for _ in 0..n {
                    let mut changed = false;
                    for q in 0..n {
                        for &r in &successors[q] {
                            let r = r as usize;
                            if k[r] != 0 {
                                continue;
                            }
                            let v = duration[r] + table[b * n + r];
                            if v < table[b * n + q] {
                                table[b * n + q] = v;
                                changed = true;
                            }
                        }
                    }
                    if !changed {
                        break;
                    }
                }
            }
        }
        CostToGo {
            step,
            bins,
            primitives: n,
            table,
            a_max,
            v_max,
        }
    }

    /// The library's largest speed over the coordinates (`a_r / T_r`, rounded up).
    pub fn v_max(&self) -> f64 {
        self.v_max
    }

    /// A lower bound of the remaining duration after a node of primitive `q` whose final
    /// centre is `dist` from the goal's box (module docs); `∞` when no path covers it.
    pub fn after(&self, q: u32, dist: f64) -> f64 {
        let at = |b: usize| self.table[b * self.primitives + q as usize];
        if self.step == 0.0 {
            return if dist > 0.0 { f64::INFINITY } else { at(0) };
        }
        // Rounded down: the bin's lower edge never exceeds dist.
        let b = (dist / self.step * (1.0 - 1e-12)).floor().max(0.0);
        if b <= self.bins as f64 {
            at(b as usize)
        } else {
            let beyond = (dist - self.bins as f64 * self.step - self.a_max).max(0.0);
            at(self.bins) + beyond / self.v_max * (1.0 - 1e-12)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force: the shortest duration over all paths of at most `depth` steps from `q`
    /// whose displacements sum to at least `dist`.
    fn brute(a: &[f64], t: &[f64], succ: &[Vec<usize>], q: usize, dist: f64, depth: usize) -> f64 {
        if depth == 0 {
            return f64::INFINITY;
        }
        succ[q]
            .iter()
            .map(|&r| {
                if a[r] >= dist {
                    t[r]
                } else {
                    t[r] + brute(a, t, succ, r, dist - a[r], depth - 1)
                }
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Primitive 3 alone: ⌈dist/8⌉ steps of 2 s.
    fn exact_loop(dist: f64) -> f64 {
        2.0 * (dist / 8.0).ceil()
    }

    #[test]
    fn table_is_a_lower_bound_and_close_to_brute_force() {
        let a = [2.0, 5.0, 0.0, 8.0];
        let t = [1.0, 1.0, 0.5, 2.0];
        let succ = vec![vec![0, 1, 2], vec![1, 2], vec![0, 1], vec![3]];
        let graph: Vec<Vec<u32>> = succ
            .iter()
            .map(|s| s.iter().map(|&r| r as u32).collect())
            .collect();
        let ctg = CostToGo::from_graph(&a, &t, &graph);
        for q in 0..4 {
            for i in 0..200 {
                let dist = i as f64 * 0.173;
                let exact = brute(&a, &t, &succ, q, dist, 14);
                let h = ctg.after(q as u32, dist);
                assert!(h <= exact + 1e-12, "q {q} dist {dist}: {h} > {exact}");
                // The bins lose at most one bin's width per step taken.
                let slack = brute(&a, &t, &succ, q, dist - 14.0 * ctg.step, 14);
                assert!(h >= slack - 1e-12, "q {q} dist {dist}: {h} < {slack}");
            }
        }
        // Hand-computed: after primitive 1, 12 m at most 5 m per 1 s takes 3 s.
        assert_eq!(ctg.after(1, 12.0), 3.0);
        // Primitive 3 loops on itself: 8 m per 2 s, 17 m → 3 steps → 6 s.
        assert_eq!(ctg.after(3, 17.0), 6.0);
        // One step is always needed: the shortest successor.
        assert_eq!(ctg.after(2, 0.0), 1.0);
        assert_eq!(ctg.after(0, 0.0), 0.5);
        // Beyond the table (4096 bins of 0.25 m): 128 steps of 2 s cover the table, the
        // rest grows at the library's largest speed (5 m/s) less one largest step (8 m).
        let far = 1824.0;
        let bound = 256.0 + (far - 1024.0 - 8.0) / 5.0;
        assert!(
            (ctg.after(3, far) - bound).abs() < 1e-6,
            "{}",
            ctg.after(3, far)
        );
        assert!(ctg.after(3, far) <= exact_loop(far));
    }
}
