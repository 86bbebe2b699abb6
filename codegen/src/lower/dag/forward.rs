//! Forward-mode derivatives on the DAG: Jacobian-vector products of a set of roots along tangent nodes.

use super::*;

impl Dag {
    /// Forward-mode derivatives (directional derivatives) of `roots` on this DAG: `tangent(k)` is the derivative of symbol k along the direction (None for zero).
    /// Each node is differentiated once however often it is shared, so the result keeps the DAG's sharing: this is what algorithmic differentiation gives where differentiating expanded expressions loses the structure.
    pub(crate) fn jvp(
        &mut self,
        roots: &[Id],
        tangent: &dyn Fn(SymId) -> Option<Id>,
    ) -> Vec<Option<Id>> {
        let mut order = self.reachable(roots);
        // Children always have smaller ids than their parents (nodes are interned bottom-up).
        order.sort_unstable();
        let mut dot: HashMap<Id, Option<Id>> = HashMap::new();
        for id in order {
            let t = self.jvp_node(id, &dot, tangent);
            dot.insert(id, t);
        }
        roots.iter().map(|r| dot[r]).collect()
    }

    pub(super) fn jvp_node(
        &mut self,
        id: Id,
        dot: &HashMap<Id, Option<Id>>,
        tangent: &dyn Fn(SymId) -> Option<Id>,
    ) -> Option<Id> {
        let d = |c: &Id| dot[c];
        match self.nodes[id].clone() {
            Node::Const(_) => None,
            Node::Var(k) => tangent(k),
            Node::Add(v) => {
                let ts: Vec<Id> = v.iter().filter_map(d).collect();
                (!ts.is_empty()).then(|| self.add(ts))
            }
            Node::Mul(v) => self.jvp_product(&v, dot),
            Node::Neg(a) => d(&a).map(|t| self.neg(t)),
            Node::Div(a, b) => {
                // (a / b)' = (a' - (a / b) b') / b
                let num = match (d(&a), d(&b)) {
                    (None, None) => return None,
                    (Some(ta), None) => ta,
                    (ta, Some(tb)) => {
                        let q = self.mul(vec![id, tb]);
                        let nq = self.neg(q);
                        match ta {
                            Some(ta) => self.add(vec![ta, nq]),
                            None => nq,
                        }
                    }
                };
                Some(self.div(num, b))
            }
            Node::Powf(a, b) => {
                // (a^b)' = a^b (b' ln a + b a' / a)
                let mut ts = vec![];
                if let Some(tb) = d(&b) {
                    let l = self.call(Func::Log, a);
                    ts.push(self.mul(vec![tb, l]));
                }
                if let Some(ta) = d(&a) {
                    let q = self.mul(vec![b, ta]);
                    ts.push(self.div(q, a));
                }
                if ts.is_empty() {
                    return None;
                }
                let s = self.add(ts);
                Some(self.mul(vec![id, s]))
            }
            Node::Call(f, a) => {
                let ta = d(&a)?;
                let factor = self.call_derivative(f, a, id);
                Some(self.mul(vec![factor, ta]))
            }
        }
    }

    /// The product rule over a product's tangents; factors without a tangent multiply the sum once instead of every term:
    /// (c x y)' = c (x' y + x y') costs 4 multiplications where c x' y + c x y' costs 6.
    pub(super) fn jvp_product(&mut self, v: &[Id], dot: &HashMap<Id, Option<Id>>) -> Option<Id> {
        let d = |c: &Id| dot[c];
        let (moving, fixed): (Vec<Id>, Vec<Id>) = v.iter().partition(|c| d(c).is_some());
        let mut terms = vec![];
        for (i, c) in moving.iter().enumerate() {
            let mut fs: Vec<Id> = moving
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, &x)| x)
                .collect();
            fs.push(d(c).expect("partitioned on tangents"));
            terms.push(self.mul(fs));
        }
        if terms.is_empty() {
            return None;
        }
        let sum = self.add(terms);
        if fixed.is_empty() {
            return Some(sum);
        }
        let mut fs = fixed;
        fs.push(sum);
        Some(self.mul(fs))
    }

    /// f'(a) for the node `id` = f(a), reusing `id` where the derivative is a function of the value (exp, tan, tanh, sqrt).
    pub(super) fn call_derivative(&mut self, f: Func, a: Id, id: Id) -> Id {
        let one = self.num(1.0);
        match f {
            Func::Sin => self.call(Func::Cos, a),
            Func::Cos => {
                let s = self.call(Func::Sin, a);
                self.neg(s)
            }
            // tan' = 1 + tan^2, tanh' = 1 - tanh^2
            Func::Tan => {
                let sq = self.mul(vec![id, id]);
                self.add(vec![one, sq])
            }
            Func::Tanh => {
                let sq = self.mul(vec![id, id]);
                let n = self.neg(sq);
                self.add(vec![one, n])
            }
            Func::Exp => id,
            Func::Log => self.div(one, a),
            Func::Sqrt => {
                let two = self.num(2.0);
                let den = self.mul(vec![two, id]);
                self.div(one, den)
            }
            Func::Atan => {
                let sq = self.mul(vec![a, a]);
                let den = self.add(vec![one, sq]);
                self.div(one, den)
            }
            Func::Sinh => self.call(Func::Cosh, a),
            Func::Cosh => self.call(Func::Sinh, a),
        }
    }
}
