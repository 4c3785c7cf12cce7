//! Non-dominated sorting and crowding distance, as NSGA-II ranks a population (Deb, Pratap, Agarwal and
//! Meyarivan, "A Fast and Elitist Multiobjective Genetic Algorithm: NSGA-II", IEEE TEC 6(2), 2002), with
//! every objective minimised (a maximised one is negated by the caller).
//!
//! Both are computed exactly as pymoo computes them (`tests`: equal fronts and bit-equal distances on 24
//! point sets against golden values made by `golden/pymoo_fronts.py`): fronts in the order the fast sort
//! finds them, and the crowding distance normalised per objective by the front's range and divided by the
//! number of objectives, infinite at either end of an objective whose range is not zero, and zero from an
//! objective whose values are all equal (a one-point front has distance 0).

/// Whether `a` dominates `b`: no worse in every objective and better in one.
pub fn dominates(a: &[f64], b: &[f64]) -> bool {
    let mut better = false;
    for (x, y) in a.iter().zip(b) {
        if x > y {
            return false;
        }
        better |= x < y;
    }
    better
}

/// The fronts of `points`, best first: the first holds every point no other dominates, each next one
/// those dominated only by earlier fronts. Indices into `points`.
pub fn fronts(points: &[Vec<f64>]) -> Vec<Vec<usize>> {
    fronts_by(points.len(), |i, j| dominates(&points[i], &points[j]))
}

/// The fronts under Deb's constrained domination (NSGA-II's Section VI): `i` dominates `j` when only `i`
/// is feasible (violation 0), when both are infeasible and `i` violates less, or when both are feasible
/// and `i` dominates `j` in the objectives. So every feasible point ranks before every infeasible one,
/// and the infeasible ones rank by how much they violate.
pub fn constrained_fronts(points: &[Vec<f64>], violations: &[f64]) -> Vec<Vec<usize>> {
    fronts_by(points.len(), |i, j| constrained_dominates((&points[i], violations[i]), (&points[j], violations[j])))
}

/// Whether `a` dominates `b` under constrained domination (see [`constrained_fronts`]), each given as
/// its objectives and its violation.
pub fn constrained_dominates((a, a_violation): (&[f64], f64), (b, b_violation): (&[f64], f64)) -> bool {
    match (a_violation > 0.0, b_violation > 0.0) {
        (false, false) => dominates(a, b),
        (false, true) => true,
        (true, false) => false,
        (true, true) => a_violation < b_violation,
    }
}

/// Deb's fast non-dominated sort of `n` points under `dominates(i, j)`.
fn fronts_by(n: usize, dominates: impl Fn(usize, usize) -> bool) -> Vec<Vec<usize>> {
    let mut fronts = Vec::new();
    if n == 0 {
        return fronts;
    }
    let mut dominating: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut dominated_by = vec![0usize; n];
    let mut current = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            if dominates(i, j) {
                dominating[i].push(j);
                dominated_by[j] += 1;
            } else if dominates(j, i) {
                dominating[j].push(i);
                dominated_by[i] += 1;
            }
        }
        if dominated_by[i] == 0 {
            current.push(i);
        }
    }
    let mut ranked = current.len();
    fronts.push(current.clone());
    while ranked < n {
        let mut next = Vec::new();
        for &i in &current {
            for &j in &dominating[i] {
                dominated_by[j] -= 1;
                if dominated_by[j] == 0 {
                    next.push(j);
                }
            }
        }
        ranked += next.len();
        fronts.push(next.clone());
        current = next;
    }
    fronts
}

/// Each point's front (0 the first) and crowding distance within it, as NSGA-II's survival and its
/// crowded-comparison tournament use them, under constrained domination.
pub fn rank_and_crowding(points: &[Vec<f64>], violations: &[f64]) -> (Vec<u32>, Vec<f64>) {
    let mut rank = vec![0u32; points.len()];
    let mut crowding = vec![0.0; points.len()];
    for (r, front) in constrained_fronts(points, violations).iter().enumerate() {
        let members: Vec<&[f64]> = front.iter().map(|&i| points[i].as_slice()).collect();
        for (&i, distance) in front.iter().zip(crowding_distances(&members)) {
            rank[i] = r as u32;
            crowding[i] = distance;
        }
    }
    (rank, crowding)
}

/// The first front alone, in index order: each point against the front of the points before it, so the
/// cost grows with the number of points times the size of the front rather than with its square (what
/// `evoadapt front` needs for a run of many genomes; NSGA-II needs every front, [`fronts`]).
pub fn first_front(points: &[Vec<f64>]) -> Vec<usize> {
    let mut front: Vec<usize> = Vec::new();
    for (i, point) in points.iter().enumerate() {
        if front.iter().any(|&j| dominates(&points[j], point)) {
            continue;
        }
        front.retain(|&j| !dominates(point, &points[j]));
        front.push(i);
    }
    front.sort_unstable();
    front
}

/// The crowding distance of each point of one front (`front[i]` its objective values).
pub fn crowding_distances(front: &[&[f64]]) -> Vec<f64> {
    let n = front.len();
    let Some(objectives) = front.first().map(|p| p.len()) else { return Vec::new() };
    let mut sums = vec![0.0; n];
    #[allow(clippy::needless_range_loop)] // `m` is a column of every point, not a position in `front`
    for m in 0..objectives {
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| front[a][m].total_cmp(&front[b][m]));
        let values: Vec<f64> = order.iter().map(|&i| front[i][m]).collect();
        let norm = values[n - 1] - values[0];
        for (k, &i) in order.iter().enumerate() {
            if norm == 0.0 {
                // pymoo divides by NaN here and counts the NaNs as 0.
                continue;
            }
            let last = if k == 0 { f64::INFINITY } else { (values[k] - values[k - 1]) / norm };
            let next = if k + 1 == n { f64::INFINITY } else { (values[k + 1] - values[k]) / norm };
            sums[i] += last + next;
        }
    }
    sums.into_iter().map(|s| s / objectives as f64).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize)]
    struct Golden {
        cases: Vec<Case>,
    }

    #[derive(serde::Deserialize)]
    struct Case {
        points: Vec<Vec<f64>>,
        rank: Vec<usize>,
        fronts: Vec<Vec<usize>>,
        crowding: Vec<Vec<Option<f64>>>,
    }

    #[test]
    fn fronts_and_crowding_distances_are_pymoos_exactly() {
        let golden: Golden = serde_json::from_str(include_str!("golden/pymoo_fronts.json")).expect("golden values");
        assert_eq!(golden.cases.len(), 24);
        for (c, case) in golden.cases.iter().enumerate() {
            let ours = fronts(&case.points);
            assert_eq!(ours, case.fronts, "case {c}: fronts, in pymoo's order");
            let mut first = case.fronts[0].clone();
            first.sort_unstable();
            assert_eq!(first_front(&case.points), first, "case {c}: the first front alone");
            for (r, front) in ours.iter().enumerate() {
                for &i in front {
                    assert_eq!(case.rank[i], r, "case {c}: point {i}");
                }
                let points: Vec<&[f64]> = front.iter().map(|&i| case.points[i].as_slice()).collect();
                let distances = crowding_distances(&points);
                let expected: Vec<f64> = case.crowding[r].iter().map(|d| d.unwrap_or(f64::INFINITY)).collect();
                assert_eq!(
                    distances.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
                    expected.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
                    "case {c}, front {r}: {distances:?} against {expected:?}"
                );
            }
        }
    }

    #[test]
    fn domination_is_strict_in_one_objective() {
        assert!(dominates(&[1.0, 2.0], &[1.0, 3.0]));
        assert!(!dominates(&[1.0, 2.0], &[1.0, 2.0]), "equal points dominate neither way");
        assert!(!dominates(&[0.0, 3.0], &[1.0, 2.0]));
        assert_eq!(fronts(&[vec![1.0, 1.0], vec![1.0, 1.0], vec![2.0, 2.0]]), vec![vec![0, 1], vec![2]]);
        assert_eq!(crowding_distances(&[&[1.0, 1.0]]), vec![0.0], "a one-point front");
    }

    #[test]
    fn feasible_points_rank_first_and_infeasible_ones_by_their_violation() {
        // Point 1 dominates everything in the objectives but violates most.
        let points = vec![vec![2.0, 2.0], vec![0.0, 0.0], vec![1.0, 3.0], vec![3.0, 3.0], vec![0.5, 0.5]];
        let violations = [0.0, 0.5, 0.0, 0.0, 0.25];
        assert_eq!(constrained_fronts(&points, &violations), vec![vec![0, 2], vec![3], vec![4], vec![1]]);
        let (rank, crowding) = rank_and_crowding(&points, &violations);
        assert_eq!(rank, vec![0, 3, 0, 1, 2]);
        assert!(crowding[0].is_infinite() && crowding[2].is_infinite());
        assert_eq!(constrained_fronts(&points, &[0.0; 5]), fronts(&points), "without violations: plain fronts");
    }
}
