//! Sharing of repeated pairs of factors and terms across the roots of a DAG (common subexpressions a hash-consed tree alone does not see).

use super::*;

impl Dag {
    /// Shares common pairs of factors between products (and of terms between sums) reachable from `roots`, returning the rewritten roots.
    ///
    /// Children of n-ary nodes are kept as sets, so `s0 s4 wy`, `s0 s4 wz` and `s0 s4 kt` each pay for `s0 s4` where binary expression trees
    /// (CasADi's, or a C compiler's CSE over them) would compute it once. Repeatedly, every pair of children that occurs in two or more nodes with at
    /// least three children becomes a node of its own (most frequent first, ties by structural hash, so the result is deterministic) until no pair repeats.
    /// Only the association of products and sums changes, so values change by rounding only.
    pub(crate) fn share_common_pairs(&mut self, roots: &[Id]) -> Vec<Id> {
        let mut roots = roots.to_vec();
        // Each round at least halves nothing in theory, but in practice a few rounds reach the fixed point; the bound keeps generator time linear.
        for _ in 0..32 {
            let pairs = self.repeated_pairs(&roots);
            if pairs.is_empty() {
                break;
            }
            roots = self.rewrite_pairs(&roots, &pairs);
        }
        roots
    }

    /// Pairs of children that occur in at least two n-ary nodes of one kind (one of them with three or more children), most frequent first.
    pub(super) fn repeated_pairs(&self, roots: &[Id]) -> Vec<Pair> {
        let mut count: HashMap<Pair, (usize, bool), crate::lower::fasthash::Build> =
            HashMap::default();
        for id in self.reachable(roots) {
            let (is_mul, v) = match &self.nodes[id] {
                Node::Mul(v) => (true, v),
                Node::Add(v) => (false, v),
                _ => continue,
            };
            // Pairs inside one node counted once, even when a child repeats (x * x).
            let mut seen: std::collections::HashSet<_, crate::lower::fasthash::Build> =
                Default::default();
            for i in 0..v.len() {
                for j in i + 1..v.len() {
                    let (a, b) = (v[i].min(v[j]), v[i].max(v[j]));
                    if seen.insert((a, b)) {
                        let e = count.entry((is_mul, a, b)).or_insert((0, false));
                        e.0 += 1;
                        e.1 |= v.len() >= 3;
                    }
                }
            }
        }
        let mut pairs: Vec<(usize, u64, u64, Pair)> = count
            .into_iter()
            .filter(|(_, (n, wide))| *n >= 2 && *wide)
            .map(|(k, (n, _))| {
                let (ha, hb) = (self.hash[k.1], self.hash[k.2]);
                (n, ha.min(hb), ha.max(hb), k)
            })
            .collect();
        // Ties by structural hash, never by node id: ids depend on the order symbolica printed terms in.
        pairs.sort_unstable_by(|x, y| {
            y.0.cmp(&x.0)
                .then(x.1.cmp(&y.1))
                .then(x.2.cmp(&y.2))
                .then(x.3 .0.cmp(&y.3 .0))
        });
        pairs.into_iter().map(|p| p.3).collect()
    }

    /// Rebuilds everything reachable from `roots` bottom-up, replacing in each node with three or more children the listed pairs (in order, while both are still there) by pair nodes.
    pub(super) fn rewrite_pairs(&mut self, roots: &[Id], pairs: &[Pair]) -> Vec<Id> {
        let rank: HashMap<Pair, usize, crate::lower::fasthash::Build> =
            pairs.iter().enumerate().map(|(i, &p)| (p, i)).collect();
        let mut order = self.reachable(roots);
        order.sort_unstable();
        let mut map: HashMap<Id, Id, crate::lower::fasthash::Build> = HashMap::default();
        for id in order {
            // A node that is not regrouped and whose children stayed is interned as itself: skip the lookup.
            let wide = matches!(&self.nodes[id], Node::Mul(v) | Node::Add(v) if v.len() >= 3);
            if !wide
                && self
                    .children_of(&self.nodes[id])
                    .iter()
                    .all(|c| map.get(c).is_none_or(|n| n == c))
            {
                map.insert(id, id);
                continue;
            }
            let node = self.nodes[id].clone();
            let m = |c: &Id| *map.get(c).unwrap_or(c);
            let new = match node {
                Node::Mul(v) | Node::Add(v) if v.len() >= 3 => {
                    let is_mul = matches!(self.nodes[id], Node::Mul(_));
                    let v: Vec<Id> = v.iter().map(m).collect();
                    let grouped = self.group_pairs(is_mul, v, &rank);
                    if grouped.len() == 1 {
                        grouped[0]
                    } else if is_mul {
                        self.intern(Node::Mul(grouped))
                    } else {
                        self.intern(Node::Add(grouped))
                    }
                }
                Node::Mul(v) => {
                    let v = v.iter().map(m).collect();
                    self.intern(Node::Mul(v))
                }
                Node::Add(v) => {
                    let v = v.iter().map(m).collect();
                    self.intern(Node::Add(v))
                }
                Node::Neg(a) => self.intern(Node::Neg(m(&a))),
                Node::Div(a, b) => self.intern(Node::Div(m(&a), m(&b))),
                Node::Powf(a, b) => self.intern(Node::Powf(m(&a), m(&b))),
                Node::Call(f, a) => self.intern(Node::Call(f, m(&a))),
                Node::Const(_) | Node::Var(_) => id,
            };
            map.insert(id, new);
        }
        roots.iter().map(|r| map[r]).collect()
    }

    /// The children `v` of one node with the best-ranked pairs replaced by pair nodes (the `rank` of a pair from [`Dag::repeated_pairs`]).
    pub(super) fn group_pairs(
        &mut self,
        is_mul: bool,
        v: Vec<Id>,
        rank: &HashMap<Pair, usize, crate::lower::fasthash::Build>,
    ) -> Vec<Id> {
        // Greedy by rank, ties by position (first i, then j): taking the candidate pairs in (rank, i, j) order and skipping those with a
        // child already taken picks what rescanning all pairs after each pick would, in O(k^2 log k) instead of O(k^3).
        let mut cand = vec![];
        for i in 0..v.len() {
            for j in i + 1..v.len() {
                let (a, b) = (v[i].min(v[j]), v[i].max(v[j]));
                if let Some(&r) = rank.get(&(is_mul, a, b)) {
                    cand.push((r, i, j));
                }
            }
        }
        cand.sort_unstable();
        let mut taken = vec![false; v.len()];
        let mut out = vec![];
        for (_, i, j) in cand {
            if taken[i] || taken[j] {
                continue;
            }
            taken[i] = true;
            taken[j] = true;
            let (a, b) = (v[i], v[j]);
            let pair = if is_mul {
                self.intern(Node::Mul(vec![a, b]))
            } else {
                self.intern(Node::Add(vec![a, b]))
            };
            out.push(pair);
        }
        let v: Vec<Id> = v
            .into_iter()
            .zip(taken)
            .filter(|(_, t)| !t)
            .map(|(c, _)| c)
            .collect();
        out.extend(v);
        out
    }
}
