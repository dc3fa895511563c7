//! The latency model of a measurement round.
//!
//! Each two-way exchange takes one slot (default 50 ms, the 20 Hz of the paper's radios) and
//! a node takes part in one exchange at a time. The round's latency is the length of a
//! greedy schedule of its exchanges.

/// Slots of a schedule of `edges` (pairs of node indices below `nodes`): greedy edge
/// colouring — each exchange takes the first slot in which both its ends are free — in the
/// better of two orders: as given, and breadth-first from the busiest node (edges by the
/// discovery index of their earlier end). Breadth-first greedy colours a tree in Δ slots
/// (optimal: each edge meets at most Δ − 1 coloured ones at its parent end and none at its
/// child end); any graph takes at most 2Δ − 1.
pub fn schedule_slots(edges: &[(usize, usize)], nodes: usize) -> usize {
    let mut degree = vec![0usize; nodes];
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); nodes];
    for &(a, b) in edges {
        degree[a] += 1;
        degree[b] += 1;
        adj[a].push(b);
        adj[b].push(a);
    }
    let mut seen = vec![usize::MAX; nodes];
    let mut next = 0;
    let mut roots: Vec<usize> = (0..nodes).collect();
    roots.sort_by_key(|&i| std::cmp::Reverse(degree[i]));
    for r in roots {
        if seen[r] != usize::MAX {
            continue;
        }
        let mut queue = std::collections::VecDeque::from([r]);
        seen[r] = next;
        next += 1;
        while let Some(v) = queue.pop_front() {
            for &w in &adj[v] {
                if seen[w] == usize::MAX {
                    seen[w] = next;
                    next += 1;
                    queue.push_back(w);
                }
            }
        }
    }
    let mut bfs: Vec<(usize, usize)> = edges.to_vec();
    bfs.sort_by_key(|&(a, b)| (seen[a].min(seen[b]), seen[a].max(seen[b])));
    greedy_slots(edges, nodes).min(greedy_slots(&bfs, nodes))
}

fn greedy_slots(edges: &[(usize, usize)], nodes: usize) -> usize {
    let mut busy: Vec<Vec<bool>> = vec![Vec::new(); nodes];
    let mut len = 0;
    for &(a, b) in edges {
        let free = |v: &Vec<bool>, s: usize| !v.get(s).copied().unwrap_or(false);
        let s = (0..).find(|&s| free(&busy[a], s) && free(&busy[b], s)).unwrap_or(0);
        for v in [a, b] {
            if busy[v].len() <= s {
                busy[v].resize(s + 1, false);
            }
            busy[v][s] = true;
        }
        len = len.max(s + 1);
    }
    len
}

/// Latency of a selection whose first `tree_edges` edges are the tree and the rest the critical
/// edges: the shorter of one schedule of everything and the tree's schedule followed by the
/// critical edges' (a strict cap's critical matchings take slots of their own).
pub fn selection_latency_ms(edges: &[(usize, usize)], tree_edges: usize, nodes: usize, slot_ms: f64) -> f64 {
    let (tree, critical) = edges.split_at(tree_edges.min(edges.len()));
    round_latency_ms(edges, nodes, slot_ms)
        .min(round_latency_ms(tree, nodes, slot_ms) + round_latency_ms(critical, nodes, slot_ms))
}

/// Round latency in milliseconds under the model above.
pub fn round_latency_ms(edges: &[(usize, usize)], nodes: usize, slot_ms: f64) -> f64 {
    schedule_slots(edges, nodes) as f64 * slot_ms
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_node_does_one_exchange_at_a_time() {
        // a star needs one slot per leaf; a perfect matching needs one slot
        assert_eq!(schedule_slots(&[(0, 1), (0, 2), (0, 3)], 4), 3);
        assert_eq!(schedule_slots(&[(0, 1), (2, 3), (4, 5)], 6), 1);
        assert_eq!(schedule_slots(&[(0, 1), (1, 2), (2, 3)], 4), 2);
        assert_eq!(round_latency_ms(&[], 3, 50.0), 0.0);
        // a tree colours in Δ slots whatever order it comes in
        let path = [(0, 1), (3, 4), (1, 2), (2, 3)];
        assert_eq!((greedy_slots(&path, 5), schedule_slots(&path, 5)), (3, 2));
    }
}
