//! The aggregator's partition of the swarm into subgraphs with a halo of shared nodes.

use std::collections::{BTreeSet, VecDeque};

/// Partition of the measurement graph — `ids` and the `links` between them (index pairs) —
/// into `k` connected regions (multi-source BFS from seeds spread by hop distance), each with a
/// halo: the outside nodes linked to it. Every link across a boundary is then inside both
/// subgraphs' solves (a critical edge the aggregator stitches through), and no core node is
/// left without its links. Deterministic in the order of `ids`.
pub fn partition(ids: &[&str], links: &BTreeSet<(usize, usize)>, k: usize) -> (Vec<Vec<String>>, Vec<Vec<String>>) {
    let n = ids.len();
    let mut adj: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n];
    for &(a, c) in links {
        if a != c {
            adj[a].insert(c);
            adj[c].insert(a);
        }
    }
    let bfs = |sources: &[usize]| -> (Vec<usize>, Vec<usize>) {
        let mut dist = vec![usize::MAX; n];
        let mut owner = vec![usize::MAX; n];
        let mut q = VecDeque::new();
        for (s, &v) in sources.iter().enumerate() {
            dist[v] = 0;
            owner[v] = s;
            q.push_back(v);
        }
        while let Some(v) = q.pop_front() {
            for &w in &adj[v] {
                if dist[w] == usize::MAX {
                    dist[w] = dist[v] + 1;
                    owner[w] = owner[v];
                    q.push_back(w);
                }
            }
        }
        (dist, owner)
    };
    let k = k.min(n).max(1);
    let mut seeds = vec![0usize];
    while seeds.len() < k {
        let (dist, _) = bfs(&seeds);
        // the farthest node (unreached nodes first: they start their own region)
        let far = (0..n).filter(|v| !seeds.contains(v)).max_by_key(|&v| (dist[v], std::cmp::Reverse(v)));
        match far {
            Some(v) => seeds.push(v),
            None => break,
        }
    }
    let (_, mut owner) = bfs(&seeds);
    // nodes no seed reaches join the first region (solved as their own component)
    for o in &mut owner {
        if *o == usize::MAX {
            *o = 0;
        }
    }
    let mut core = vec![Vec::new(); seeds.len()];
    for v in 0..n {
        core[owner[v]].push(ids[v].to_string());
    }
    let mut halo = vec![Vec::new(); seeds.len()];
    for v in 0..n {
        let linked: BTreeSet<usize> = adj[v].iter().map(|&w| owner[w]).filter(|&g| g != owner[v]).collect();
        for g in linked {
            halo[g].push(ids[v].to_string());
        }
    }
    (core, halo)
}
