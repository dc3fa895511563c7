//! The latency model of a measurement round.
//!
//! Each two-way exchange takes one slot (default 50 ms, the 20 Hz of the paper's radios) and
//! a node takes part in one exchange at a time. The round's latency is the length of a
//! greedy schedule of its exchanges.

/// Slots of a greedy schedule of `edges` (pairs of node indices below `nodes`): each
/// exchange, in the order given, takes the first slot in which both its ends are free
/// (greedy edge colouring: at most 2Δ − 1 slots for maximum degree Δ).
pub fn schedule_slots(edges: &[(usize, usize)], nodes: usize) -> usize {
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
    }
}
