//! A fast, deterministic hasher for the generator's integer-keyed maps (DAG interning, pair counting): the standard SipHash was a
//! third of lowering the 32-link pendulum on a cart (issue 34). Not resistant to adversarial keys, which these maps never see (node ids
//! and nodes the generator built itself); no map hashed with it is iterated where the order would reach the output.

use std::hash::{BuildHasherDefault, Hasher};

/// The multiply-rotate hash of rustc's FxHasher.
#[derive(Default, Clone, Copy)]
pub(crate) struct Fx(u64);

const K: u64 = 0xf135_7aea_2e62_a9c5;

impl Hasher for Fx {
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut b = [0u8; 8];
            b[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(b));
        }
    }
    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(5) ^ i).wrapping_mul(K);
    }
    fn write_usize(&mut self, i: usize) {
        self.write_u64(i as u64);
    }
    fn write_u32(&mut self, i: u32) {
        self.write_u64(i as u64);
    }
    fn write_u8(&mut self, i: u8) {
        self.write_u64(i as u64);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

/// `HashMap<K, V, Build>::default()` hashes with [`Fx`].
pub(crate) type Build = BuildHasherDefault<Fx>;
