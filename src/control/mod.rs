//! Linear control design for the outer loop: state-space systems ([`statespace`]), the continuous algebraic Riccati equation ([`riccati`]), LQR and pole placement ([`lqr`]) and Glover-McFarlane loop shaping ([`lsdp`]); [`crate::sim::outer`] builds the per-channel controllers from them.

pub mod lqr;
pub mod lsdp;
pub mod riccati;
pub mod statespace;
