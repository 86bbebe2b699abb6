//! The symbolic stages, the only users of symbolica ([`cas`]): the equations of motion of a mechanics spec ([`mechanics`], giving the
//! [`mechanics::Plant`]), the dynamic extension ([`extend`]), the derivation of the laws ([`derive`]) and of the estimator's Jacobians
//! ([`measurements`]).

pub mod cas;
pub mod derive;
pub mod extend;
pub mod measurements;
pub mod mechanics;
pub mod zero;
