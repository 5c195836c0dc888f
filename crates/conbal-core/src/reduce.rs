//! Sums of per-chunk values along a fixed binary tree, so that a sum comes out with the same bits
//! whether one process holds every chunk or several processes hold contiguous runs of them.
//!
//! The tree is the dyadic one over the chunk indices 0..n: node (l, k) covers the chunks
//! [k 2^l, (k + 1) 2^l) that exist, and its value is its left child's combined with its right
//! child's (the left child's alone where the right one is past the end). A process holding the
//! chunks [a, b) computes the values of the largest nodes inside its run ([`nodes`], at most two
//! per level); with every process's nodes, any process finds the root ([`root`]) by the same
//! combinations in the same order as [`fold`] over all chunks at once. Adding floating-point
//! numbers is not associative, so the order is what makes results independent of the split.

/// A node of the tree: its level l, its index k (it covers chunks [k 2^l, (k + 1) 2^l)) and its
/// value.
pub type Node<T> = (u32, u64, T);

/// The value of every chunk of `v` folded along the tree (`None` for no chunks).
pub fn fold<T: Copy>(v: &[T], f: impl Fn(T, T) -> T + Copy) -> Option<T> {
    let n = v.len() as u64;
    (n > 0).then(|| value(v, 0, n, levels(n), 0, f))
}

/// Levels of the tree over n chunks: the root is at level ⌈log2 n⌉.
fn levels(n: u64) -> u32 {
    n.max(1).next_power_of_two().trailing_zeros()
}

/// Value of node (l, k) over the chunks `v` that start at chunk `first`, all inside it; `n` is
/// the total chunk count.
fn value<T: Copy>(v: &[T], first: u64, n: u64, l: u32, k: u64, f: impl Fn(T, T) -> T + Copy) -> T {
    if l == 0 {
        return v[(k - first) as usize];
    }
    let left = value(v, first, n, l - 1, 2 * k, f);
    let right_start = (2 * k + 1) << (l - 1);
    if right_start >= n {
        left
    } else {
        f(left, value(v, first, n, l - 1, 2 * k + 1, f))
    }
}

/// The largest nodes inside the run of chunks [first, first + v.len()) of a tree over `n` chunks,
/// with their values (`v` holds the run's chunk values), in chunk order.
pub fn nodes<T: Copy>(v: &[T], first: u64, n: u64, f: impl Fn(T, T) -> T + Copy) -> Vec<Node<T>> {
    let end = first + v.len() as u64;
    let mut out = Vec::new();
    let mut a = first;
    let top = levels(n);
    while a < end {
        // The highest level at which a is a node's start and the node's chunks (up to n) lie
        // inside the run.
        let mut l = 0;
        while l < top {
            let up = l + 1;
            if !a.is_multiple_of(1u64 << up) {
                break;
            }
            let stop = (a + (1u64 << up)).min(n);
            if stop > end {
                break;
            }
            l = up;
            if a + (1u64 << l) >= n {
                break;
            }
        }
        out.push((l, a >> l, value(v, first, n, l, a >> l, f)));
        a = (a + (1u64 << l)).min(n).max(a + 1);
    }
    out
}

/// The nodes of two sets of runs together (each set from [`nodes`] or [`merge`], their chunks
/// disjoint), with every pair of siblings both present combined into their parent (and a left
/// child without a right sibling raised to its parent): the largest nodes of the union, so that a
/// merged set stays at most two nodes per level and contiguous run. [`root`] of the result is
/// [`root`] of the two sets together; the order of `a` and `b` does not matter.
pub fn merge<T: Copy>(
    a: Vec<Node<T>>,
    b: Vec<Node<T>>,
    n: u64,
    f: impl Fn(T, T) -> T + Copy,
) -> Vec<Node<T>> {
    let mut all = a;
    all.extend(b);
    all.sort_by_key(|(l, k, _)| (*k << *l, *l));
    let top = levels(n);
    let mut out: Vec<Node<T>> = Vec::with_capacity(all.len());
    for node in all {
        out.push(node);
        while let Some(&(l, k, v)) = out.last() {
            if l < top && k % 2 == 0 && ((k + 1) << l) >= n {
                // No right sibling: the parent's value is this node's.
                *out.last_mut().expect("a node") = (l + 1, k / 2, v);
                continue;
            }
            match out.len().checked_sub(2).map(|q| out[q]) {
                Some((l0, k0, v0)) if l0 == l && k % 2 == 1 && k0 + 1 == k => {
                    out.pop();
                    *out.last_mut().expect("a node") = (l + 1, k / 2, f(v0, v));
                }
                _ => break,
            }
        }
    }
    out
}

/// The root of the tree over `n` chunks from the nodes of every run (any order; together they
/// must cover the chunks exactly): the same value as [`fold`] over all chunk values. `None` for
/// no chunks or nodes that do not cover them.
pub fn root<T: Copy>(nodes: &[Node<T>], n: u64, f: impl Fn(T, T) -> T + Copy) -> Option<T> {
    if n == 0 {
        return None;
    }
    let mut sorted: Vec<&Node<T>> = nodes.iter().collect();
    sorted.sort_by_key(|(l, k, _)| (*k << *l, *l));
    fn find<T: Copy>(
        sorted: &[&Node<T>],
        n: u64,
        l: u32,
        k: u64,
        f: impl Fn(T, T) -> T + Copy,
    ) -> Option<T> {
        let start = k << l;
        if let Ok(q) = sorted.binary_search_by_key(&(start, l), |(l2, k2, _)| (*k2 << *l2, *l2)) {
            return Some(sorted[q].2);
        }
        if l == 0 {
            return None;
        }
        let left = find(sorted, n, l - 1, 2 * k, f)?;
        if ((2 * k + 1) << (l - 1)) >= n {
            Some(left)
        } else {
            Some(f(left, find(sorted, n, l - 1, 2 * k + 1, f)?))
        }
    }
    find(&sorted, n, levels(n), 0, f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::lcg;

    fn add(a: f64, b: f64) -> f64 {
        a + b
    }

    /// n values of very different magnitudes, so that a different order changes the bits.
    fn spread_values(n: usize, seed: &mut u64) -> Vec<f64> {
        (0..n)
            .map(|_| lcg(seed) * 10f64.powi((lcg(seed) * 30.0) as i32))
            .collect()
    }

    /// The bounds of `parts` runs of 0..n at random cut points (some runs empty), ascending.
    fn random_cuts(n: usize, parts: usize, seed: &mut u64) -> Vec<usize> {
        let mut cuts: Vec<usize> = (1..parts)
            .map(|_| ((lcg(seed) + 0.5) * n as f64) as usize % n)
            .collect();
        cuts.push(0);
        cuts.push(n);
        cuts.sort();
        cuts
    }

    #[test]
    fn fold_is_the_dyadic_tree() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        // ((1 + 2) + (3 + 4)) + 5, checked with terms whose sums round differently by order.
        assert_eq!(fold(&v, add), Some(15.0));
        let w = [1e16, 1.0, -1e16, 1.0, 1.0];
        let expect = ((1e16 + 1.0) + (-1e16 + 1.0)) + 1.0;
        assert_eq!(fold(&w, add), Some(expect));
        assert_eq!(fold::<f64>(&[], add), None);
        assert_eq!(fold(&[7.0], add), Some(7.0));
    }

    #[test]
    fn any_split_into_runs_gives_the_same_bits() {
        let mut seed = 11u64;
        for n in 1..70usize {
            let v = spread_values(n, &mut seed);
            let whole = fold(&v, add).unwrap();
            for parts in 1..=6usize.min(n) {
                let cuts = random_cuts(n, parts, &mut seed);
                let mut all = Vec::new();
                for w in cuts.windows(2) {
                    // Every split, including empty runs and runs at either end.
                    let (a, b) = (w[0], w[1]);
                    let ns = nodes(&v[a..b], a as u64, n as u64, add);
                    assert!(ns.len() <= 2 * 64);
                    all.extend(ns);
                }
                assert_eq!(
                    root(&all, n as u64, add).unwrap().to_bits(),
                    whole.to_bits(),
                    "n {n}, cuts {cuts:?}"
                );
            }
        }
    }

    #[test]
    fn every_three_way_split_of_small_trees_gives_the_same_bits() {
        for n in 1..20u64 {
            let v: Vec<f64> = (0..n)
                .map(|x| 1.0 / (x as f64 + 3.0) * 1e3f64.powi(x as i32 % 5))
                .collect();
            let whole = fold(&v, add).unwrap().to_bits();
            for a in 0..=n {
                for b in a..=n {
                    let (a, b) = (a as usize, b as usize);
                    let mut all = nodes(&v[..a], 0, n, add);
                    all.extend(nodes(&v[a..b], a as u64, n, add));
                    all.extend(nodes(&v[b..], b as u64, n, add));
                    assert_eq!(
                        root(&all, n, add).map(f64::to_bits),
                        Some(whole),
                        "{n} {a} {b}"
                    );
                }
            }
        }
    }

    #[test]
    fn missing_runs_are_noticed() {
        let v = [1.0, 2.0, 3.0, 4.0];
        let ns = nodes(&v[..2], 0, 4, add);
        assert_eq!(root(&ns, 4, add), None);
    }

    #[test]
    fn merged_runs_give_the_same_bits_and_stay_small() {
        let mut seed = 5u64;
        for n in 1..80usize {
            let v = spread_values(n, &mut seed);
            let whole = fold(&v, add).unwrap().to_bits();
            for parts in 1..=7usize.min(n) {
                let cuts = random_cuts(n, parts, &mut seed);
                let sets: Vec<Vec<Node<f64>>> = cuts
                    .windows(2)
                    .map(|w| nodes(&v[w[0]..w[1]], w[0] as u64, n as u64, add))
                    .collect();
                // Merged in a scrambled order, as a butterfly over ranks pairs them.
                let mut order: Vec<usize> = (0..sets.len()).collect();
                order.sort_by_key(|&q| (q * 7 + n) % sets.len());
                let mut acc = Vec::new();
                for &q in &order {
                    acc = merge(acc, sets[q].clone(), n as u64, add);
                }
                assert_eq!(root(&acc, n as u64, add).map(f64::to_bits), Some(whole));
                // Every run merged: the root alone is left.
                assert_eq!(acc.len(), 1, "n {n}, cuts {cuts:?}: {acc:?}");
                // Two adjacent runs merged stay at most two nodes per level.
                if sets.len() >= 2 {
                    let two = merge(sets[0].clone(), sets[1].clone(), n as u64, add);
                    assert!(two.len() <= 2 * (levels(n as u64) as usize + 1));
                    assert_eq!(
                        root(
                            &merge(two, sets[2..].concat(), n as u64, add),
                            n as u64,
                            add
                        )
                        .map(f64::to_bits),
                        Some(whole)
                    );
                }
            }
        }
    }
}
