//! The latency model of a measurement round.
//!
//! Each two-way exchange takes one slot (default 50 ms, the 20 Hz of the paper's radios) and
//! a node takes part in one exchange at a time. Exchanges are list-scheduled in the order
//! given: each takes the first slot in which both its ends are free. The round's latency is
//! the schedule's length.

/// Slots of a list schedule of `edges` (pairs of node indices below `nodes`).
pub fn schedule_slots(edges: &[(usize, usize)], nodes: usize) -> usize {
    let mut free = vec![0usize; nodes];
    let mut len = 0;
    for &(a, b) in edges {
        let s = free[a].max(free[b]);
        free[a] = s + 1;
        free[b] = s + 1;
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
