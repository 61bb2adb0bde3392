//! The analytic reference the ground uploads to the vehicle before arm (docs/protocol.md §6.8), so
//! that the vehicle can fly the trajectory's shape through a gap in the setpoints
//! (docs/failsafe.md, "Preview").
//!
//! The class is the paper scenarios': per axis x_d, y_d, z_d a small tree of sums and products
//! (at most [`MAX_DEPTH`] levels, [`MAX_NODES`] nodes) over constants, sinusoids and the gate
//! (16). Evaluation mirrors the ground's `Signal::eval` node for node with the shared arithmetic
//! of [`crate::waveform`], so it is bit-identical to it for the same tree. Nothing here
//! allocates: a description is a fixed array of nodes.
//!
//! Blob layout (what the upload chunks carry, zero-padded to whole chunks):
//!
//! ```text
//! byte 0 : format version (1)
//! then   : the x, y and z trees, each in prefix order; a node is a tag byte
//!          (kind << 4 | child count) followed by its parameters, f64 LE:
//!          kind 0 const (value), 1 sin (amp, ω [rad/s], phase [rad]), 2 gate (t1, t2 [s],
//!          p1, p2 [1/s]), 3 sum, 4 product (no parameters, `count` children follow)
//! rest   : zero bytes
//! ```

use crate::waveform::{
    Deriv, ONE, const_deriv, deriv_add, deriv_mul, gate_deriv, product_start, sin_deriv,
};

/// Format version, byte 0 of the blob.
pub const FORMAT_VERSION: u8 = 1;
/// Most nodes in one axis's tree.
pub const MAX_NODES: usize = 12;
/// Deepest tree (root at depth 1): a sum of products of sums of blocks.
pub const MAX_DEPTH: usize = 3;
/// Most terms of a sum.
pub const MAX_TERMS: usize = 4;
/// Most factors of a product.
pub const MAX_FACTORS: usize = 3;
/// Longest blob \[bytes\]: 16 chunks of 16 bytes.
pub const MAX_BLOB_LEN: usize = 256;
/// Axes described: x_d, y_d, z_d (ψ_d is not: the hold keeps its yaw trim).
pub const AXES: usize = 3;

/// One node of a tree.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Node {
    /// A constant (unit of the axis, m).
    Const(f64),
    /// `amp · sin(w t + phase)`: amp \[m\], w [rad/s], phase \[rad\].
    Sin {
        /// Amplitude \[m\].
        amp: f64,
        /// Angular frequency [rad/s].
        w: f64,
        /// Phase \[rad\].
        phase: f64,
    },
    /// The gate (16): switch-on / off times t1, t2 \[s\], rates p1, p2 [1/s].
    Gate {
        /// Switch-on time \[s\].
        t1: f64,
        /// Switch-off time \[s\].
        t2: f64,
        /// Switch-on rate [1/s].
        p1: f64,
        /// Switch-off rate [1/s].
        p2: f64,
    },
    /// Sum of the next `n` subtrees.
    Sum(u8),
    /// Product of the next `n` subtrees.
    Product(u8),
}

impl Node {
    fn kind(&self) -> u8 {
        match self {
            Node::Const(_) => 0,
            Node::Sin { .. } => 1,
            Node::Gate { .. } => 2,
            Node::Sum(_) => 3,
            Node::Product(_) => 4,
        }
    }

    fn children(&self) -> usize {
        match self {
            Node::Sum(n) | Node::Product(n) => usize::from(*n),
            _ => 0,
        }
    }

    fn params(&self) -> ([f64; 4], usize) {
        match *self {
            Node::Const(v) => ([v, 0.0, 0.0, 0.0], 1),
            Node::Sin { amp, w, phase } => ([amp, w, phase, 0.0], 3),
            Node::Gate { t1, t2, p1, p2 } => ([t1, t2, p1, p2], 4),
            Node::Sum(_) | Node::Product(_) => ([0.0; 4], 0),
        }
    }
}

/// Why a description was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PreviewError {
    /// Byte 0 is not [`FORMAT_VERSION`].
    Version,
    /// The blob ends inside a tree, or is longer than [`MAX_BLOB_LEN`].
    Length,
    /// An unknown node kind, or bytes after the trees that are not zero.
    Malformed,
    /// A parameter is NaN or infinite.
    NonFinite,
    /// Past [`MAX_NODES`], [`MAX_DEPTH`], [`MAX_TERMS`] or [`MAX_FACTORS`].
    TooLarge,
}

impl core::fmt::Display for PreviewError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            PreviewError::Version => "unknown format version",
            PreviewError::Length => "truncated or too long",
            PreviewError::Malformed => "malformed node",
            PreviewError::NonFinite => "non-finite parameter",
            PreviewError::TooLarge => "tree too large",
        })
    }
}

impl std::error::Error for PreviewError {}

/// One axis's tree, prefix order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisTree {
    nodes: [Node; MAX_NODES],
    len: usize,
}

impl Default for AxisTree {
    /// The constant 0.
    fn default() -> Self {
        AxisTree {
            nodes: [Node::Const(0.0); MAX_NODES],
            len: 1,
        }
    }
}

impl AxisTree {
    /// The tree of `nodes` (prefix order), checked against the class's bounds.
    pub fn new(nodes: &[Node]) -> Result<Self, PreviewError> {
        if nodes.is_empty() || nodes.len() > MAX_NODES {
            return Err(PreviewError::TooLarge);
        }
        let mut tree = AxisTree {
            nodes: [Node::Const(0.0); MAX_NODES],
            len: nodes.len(),
        };
        tree.nodes[..nodes.len()].copy_from_slice(nodes);
        let end = tree.check(0, 1)?;
        if end != nodes.len() {
            return Err(PreviewError::Malformed);
        }
        Ok(tree)
    }

    /// The nodes, prefix order.
    pub fn nodes(&self) -> &[Node] {
        &self.nodes[..self.len]
    }

    /// Checks the subtree at `i` (at `depth`), returning the index after it.
    fn check(&self, i: usize, depth: usize) -> Result<usize, PreviewError> {
        let node = self.nodes[..self.len]
            .get(i)
            .ok_or(PreviewError::Malformed)?;
        if depth > MAX_DEPTH {
            return Err(PreviewError::TooLarge);
        }
        let (p, n) = node.params();
        if p[..n].iter().any(|v| !v.is_finite()) {
            return Err(PreviewError::NonFinite);
        }
        let max = match node {
            Node::Sum(_) => MAX_TERMS,
            Node::Product(_) => MAX_FACTORS,
            _ => 0,
        };
        if node.children() > max {
            return Err(PreviewError::TooLarge);
        }
        let mut next = i + 1;
        for _ in 0..node.children() {
            next = self.check(next, depth + 1)?;
        }
        Ok(next)
    }

    /// Value and derivatives 0..=4 at `t` [s mission time].
    pub fn eval(&self, t: f64) -> Deriv {
        self.eval_at(0, t).0
    }

    /// The subtree at `i`: its derivatives and the index after it. Recursion is bounded by
    /// [`MAX_DEPTH`], checked when the tree was made.
    fn eval_at(&self, i: usize, t: f64) -> (Deriv, usize) {
        match self.nodes[i] {
            Node::Const(v) => (const_deriv(v), i + 1),
            Node::Sin { amp, w, phase } => (sin_deriv(amp, w, phase, t), i + 1),
            Node::Gate { t1, t2, p1, p2 } => (gate_deriv(t, t1, t2, p1, p2), i + 1),
            Node::Sum(n) => {
                let (mut acc, mut next) = ([0.0; 5], i + 1);
                for _ in 0..n {
                    let (d, after) = self.eval_at(next, t);
                    acc = deriv_add(&acc, &d);
                    next = after;
                }
                (acc, next)
            }
            Node::Product(n) => {
                if n == 0 {
                    return (ONE, i + 1);
                }
                let (first, mut next) = self.eval_at(i + 1, t);
                let mut acc = product_start(first);
                for _ in 1..n {
                    let (d, after) = self.eval_at(next, t);
                    acc = deriv_mul(&acc, &d);
                    next = after;
                }
                (acc, next)
            }
        }
    }
}

/// The uploaded reference: x_d, y_d, z_d.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PreviewReference {
    /// The trees of x_d, y_d, z_d \[m\].
    pub axes: [AxisTree; AXES],
}

impl PreviewReference {
    /// `[x_d, y_d, z_d]` with derivatives 0..=4 at `t` [s mission time].
    pub fn sample(&self, t: f64) -> [Deriv; AXES] {
        [
            self.axes[0].eval(t),
            self.axes[1].eval(t),
            self.axes[2].eval(t),
        ]
    }

    /// Writes the blob into `out`, zero-padded to a multiple of `chunk` bytes; returns its length.
    /// `Length` if it does not fit in [`MAX_BLOB_LEN`].
    pub fn encode(
        &self,
        chunk: usize,
        out: &mut [u8; MAX_BLOB_LEN],
    ) -> Result<usize, PreviewError> {
        out.fill(0);
        out[0] = FORMAT_VERSION;
        let mut at = 1;
        for axis in &self.axes {
            for node in axis.nodes() {
                let (p, n) = node.params();
                let need = 1 + 8 * n;
                let dst = out.get_mut(at..at + need).ok_or(PreviewError::Length)?;
                // Child counts are ≤ MAX_TERMS (checked), so they fit the low nibble.
                dst[0] = node.kind() << 4 | node.children() as u8;
                for (k, v) in p[..n].iter().enumerate() {
                    dst[1 + 8 * k..9 + 8 * k].copy_from_slice(&v.to_le_bytes());
                }
                at += need;
            }
        }
        let len = at.div_ceil(chunk.max(1)) * chunk.max(1);
        if len > MAX_BLOB_LEN {
            return Err(PreviewError::Length);
        }
        Ok(len)
    }

    /// Parses a blob (as assembled from the chunks, padding included).
    pub fn parse(blob: &[u8]) -> Result<Self, PreviewError> {
        if blob.len() > MAX_BLOB_LEN || blob.is_empty() {
            return Err(PreviewError::Length);
        }
        if blob[0] != FORMAT_VERSION {
            return Err(PreviewError::Version);
        }
        let mut at = 1;
        let mut out = PreviewReference::default();
        for axis in out.axes.iter_mut() {
            let mut nodes = [Node::Const(0.0); MAX_NODES];
            let mut len = 0;
            // Subtrees still to read: the root, then each node's children.
            let mut pending = 1usize;
            while pending > 0 {
                let slot = nodes.get_mut(len).ok_or(PreviewError::TooLarge)?;
                let &tag = blob.get(at).ok_or(PreviewError::Length)?;
                let (kind, count) = (tag >> 4, tag & 0x0F);
                let n_params = match kind {
                    0 => 1,
                    1 => 3,
                    2 => 4,
                    3 | 4 => 0,
                    _ => return Err(PreviewError::Malformed),
                };
                if kind < 3 && count != 0 {
                    return Err(PreviewError::Malformed);
                }
                let mut p = [0.0; 4];
                for (k, v) in p.iter_mut().take(n_params).enumerate() {
                    let s = at + 1 + 8 * k;
                    let b = blob.get(s..s + 8).ok_or(PreviewError::Length)?;
                    let mut a = [0u8; 8];
                    a.copy_from_slice(b);
                    *v = f64::from_le_bytes(a);
                }
                *slot = match kind {
                    0 => Node::Const(p[0]),
                    1 => Node::Sin {
                        amp: p[0],
                        w: p[1],
                        phase: p[2],
                    },
                    2 => Node::Gate {
                        t1: p[0],
                        t2: p[1],
                        p1: p[2],
                        p2: p[3],
                    },
                    3 => Node::Sum(count),
                    _ => Node::Product(count),
                };
                len += 1;
                at += 1 + 8 * n_params;
                pending = pending - 1 + usize::from(count);
            }
            *axis = AxisTree::new(&nodes[..len])?;
        }
        if blob[at..].iter().any(|&b| b != 0) {
            return Err(PreviewError::Malformed);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_x() -> AxisTree {
        AxisTree::new(&[
            Node::Product(2),
            Node::Sum(2),
            Node::Const(-0.5),
            Node::Sin {
                amp: -0.5,
                w: 5.0 / core::f64::consts::PI,
                phase: 0.0,
            },
            Node::Gate {
                t1: 20.0,
                t2: 88.0,
                p1: 0.3,
                p2: 0.3,
            },
        ])
        .expect("paper x")
    }

    #[test]
    fn blob_round_trips_and_rejects_damage() {
        let r = PreviewReference {
            axes: [paper_x(), AxisTree::default(), paper_x()],
        };
        let mut buf = [0u8; MAX_BLOB_LEN];
        let n = r.encode(16, &mut buf).expect("fits");
        assert_eq!(n % 16, 0);
        // 1 + (5 tags + 8 f64) · 2 + (1 tag + 1 f64) = 148 bytes, padded to 160.
        assert_eq!(n, 160);
        assert_eq!(PreviewReference::parse(&buf[..n]), Ok(r));
        let mut bad = buf;
        bad[0] = 2;
        assert_eq!(
            PreviewReference::parse(&bad[..n]),
            Err(PreviewError::Version)
        );
        let mut bad = buf;
        bad[1] = 0x70;
        assert_eq!(
            PreviewReference::parse(&bad[..n]),
            Err(PreviewError::Malformed)
        );
        let mut bad = buf;
        bad[n - 1] = 1;
        assert_eq!(
            PreviewReference::parse(&bad[..n]),
            Err(PreviewError::Malformed)
        );
        let mut bad = buf;
        bad[4..12].copy_from_slice(&f64::NAN.to_le_bytes());
        assert_eq!(
            PreviewReference::parse(&bad[..n]),
            Err(PreviewError::NonFinite)
        );
        assert_eq!(
            PreviewReference::parse(&buf[..40]),
            Err(PreviewError::Length)
        );
    }

    #[test]
    fn bounds_are_checked() {
        let c = Node::Const(1.0);
        assert_eq!(
            AxisTree::new(&[Node::Product(4), c, c, c, c]),
            Err(PreviewError::TooLarge)
        );
        assert_eq!(
            AxisTree::new(&[
                Node::Sum(1),
                Node::Product(1),
                Node::Sum(1),
                Node::Sum(1),
                c
            ]),
            Err(PreviewError::TooLarge)
        );
        assert_eq!(
            AxisTree::new(&[Node::Sum(2), c]),
            Err(PreviewError::Malformed)
        );
        assert_eq!(AxisTree::new(&[c, c]), Err(PreviewError::Malformed));
        assert!(AxisTree::new(&[Node::Product(0)]).is_ok());
    }
}
