//! Pareto-front measures on points of returns, every objective maximized: which points are
//! non-dominated, the hypervolume they dominate above a reference point, and the sparsity of a
//! front. The definitions are MORL-Baselines' (hypervolume as pymoo computes it for minimized
//! negated points, sparsity from PGMORL); `tests/front.rs` checks them against pymoo.

/// `a` dominates `b`: at least as good in every objective and better in one.
pub fn dominates(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| x >= y) && a.iter().zip(b).any(|(x, y)| x > y)
}

/// For each point, whether no other point dominates it (equal points are all kept).
pub fn non_dominated(points: &[Vec<f64>]) -> Vec<bool> {
    points
        .iter()
        .map(|p| !points.iter().any(|q| dominates(q, p)))
        .collect()
}

/// The volume of the region above `reference` that the points dominate (every objective
/// maximized). Points that are not strictly above the reference in every objective add
/// nothing. Exact, by slicing along the last objective: `O(n^d)` for `n` points in `d`
/// objectives, meant for fronts of tens of points.
pub fn hypervolume(points: &[Vec<f64>], reference: &[f64]) -> f64 {
    let above: Vec<Vec<f64>> = points
        .iter()
        .filter(|p| p.len() == reference.len() && p.iter().zip(reference).all(|(x, r)| x > r))
        .cloned()
        .collect();
    slices(above, reference)
}

fn slices(mut points: Vec<Vec<f64>>, reference: &[f64]) -> f64 {
    let d = reference.len();
    if points.is_empty() || d == 0 {
        return 0.0;
    }
    if d == 1 {
        return points.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max) - reference[0];
    }
    // Best first along the last objective: the slice between the i-th and the next value is
    // dominated exactly by the first i + 1 points' projections.
    points.sort_by(|a, b| b[d - 1].total_cmp(&a[d - 1]));
    let mut volume = 0.0;
    for i in 0..points.len() {
        let lower = points.get(i + 1).map_or(reference[d - 1], |p| p[d - 1]);
        let height = points[i][d - 1] - lower;
        if height > 0.0 {
            let projected: Vec<Vec<f64>> = points[..=i].iter().map(|p| p[..d - 1].to_vec()).collect();
            volume += height * slices(projected, &reference[..d - 1]);
        }
    }
    volume
}

/// PGMORL's sparsity of a front: per objective, the squared gaps between consecutive sorted
/// values, summed over objectives and divided by `n − 1` (0 for fewer than two points).
pub fn sparsity(front: &[Vec<f64>]) -> f64 {
    if front.len() < 2 {
        return 0.0;
    }
    let d = front[0].len();
    let mut total = 0.0;
    for k in 0..d {
        let mut values: Vec<f64> = front.iter().map(|p| p[k]).collect();
        values.sort_by(f64::total_cmp);
        total += values
            .windows(2)
            .map(|w| (w[1] - w[0]) * (w[1] - w[0]))
            .sum::<f64>();
    }
    total / (front.len() - 1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_dimensional_staircase() {
        // Boxes above (0, 0): [0,1]×[0,3] ∪ [0,2]×[0,2] ∪ [0,3]×[0,1] = 3 + 2 + 1 = 6.
        let points = vec![vec![1.0, 3.0], vec![2.0, 2.0], vec![3.0, 1.0]];
        assert_eq!(hypervolume(&points, &[0.0, 0.0]), 6.0);
        // A dominated point adds nothing; a point below the reference neither.
        let mut more = points.clone();
        more.push(vec![1.0, 1.0]);
        more.push(vec![-1.0, 10.0]);
        assert_eq!(hypervolume(&more, &[0.0, 0.0]), 6.0);
        assert_eq!(non_dominated(&more), vec![true, true, true, false, true]);
    }

    #[test]
    fn three_dimensional_union_of_two_boxes() {
        // [0,2]×[0,1]×[0,1] ∪ [0,1]×[0,2]×[0,1]: 2 + 2 − 1 = 3.
        let points = vec![vec![2.0, 1.0, 1.0], vec![1.0, 2.0, 1.0]];
        assert_eq!(hypervolume(&points, &[0.0, 0.0, 0.0]), 3.0);
    }

    #[test]
    fn sparsity_of_an_even_front() {
        // Gaps of 1 in both objectives: (1 + 1) · 2 / (3 − 1) = 2.
        let front = vec![vec![0.0, 2.0], vec![1.0, 1.0], vec![2.0, 0.0]];
        assert_eq!(sparsity(&front), 2.0);
        assert_eq!(sparsity(&front[..1]), 0.0);
    }
}
