//! The reference as the vehicle's preview describes it (`common::preview_ref`): x_d, y_d, z_d of
//! a [`Reference`] whose signals are sums and products of constants, sines and gates within the
//! description's bounds. Anything else (a waypoint plan's polynomials, a table, a step, a ramp, a
//! rise, a tree too large) is not previewable: the station flies without preview, as before.

use common::preview_ref::{AxisTree, MAX_NODES, Node, PreviewReference};

use crate::trajectory::Reference;
use crate::waveform::{Signal, sin_omega};

/// The description of `reference`'s x_d, y_d, z_d, or why it has none.
pub fn describe(reference: &Reference) -> Result<PreviewReference, String> {
    let mut out = PreviewReference::default();
    for (i, (name, s)) in [
        ("x", &reference.x),
        ("y", &reference.y),
        ("z", &reference.z),
    ]
    .into_iter()
    .enumerate()
    {
        let mut nodes = Vec::with_capacity(MAX_NODES);
        flatten(s, &mut nodes).map_err(|e| format!("reference.{name}: {e}"))?;
        out.axes[i] =
            AxisTree::new(&nodes).map_err(|e| format!("reference.{name}: {e} (preview bounds)"))?;
    }
    Ok(out)
}

/// Appends `s`'s nodes in prefix order.
fn flatten(s: &Signal, nodes: &mut Vec<Node>) -> Result<(), String> {
    let count = |n: usize| u8::try_from(n).map_err(|_| "too many children".to_string());
    match s {
        Signal::Const { value } => nodes.push(Node::Const(*value)),
        Signal::Sin {
            amp,
            omega,
            omega_per_pi,
            phase,
        } => nodes.push(Node::Sin {
            amp: *amp,
            w: sin_omega(*omega, *omega_per_pi),
            phase: *phase,
        }),
        Signal::Gate { t1, t2, p1, p2 } => nodes.push(Node::Gate {
            t1: *t1,
            t2: *t2,
            p1: *p1,
            p2: *p2,
        }),
        Signal::Sum { terms } => {
            nodes.push(Node::Sum(count(terms.len())?));
            terms.iter().try_for_each(|t| flatten(t, nodes))?;
        }
        Signal::Product { factors } => {
            nodes.push(Node::Product(count(factors.len())?));
            factors.iter().try_for_each(|f| flatten(f, nodes))?;
        }
        other => {
            let kind = match other {
                Signal::Rise { .. } => "rise",
                Signal::Step { .. } => "step",
                Signal::Ramp { .. } => "ramp",
                Signal::Table { .. } => "table",
                _ => "waypoint plan",
            };
            return Err(format!("a {kind} is not previewable"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_vehicle_evaluates_the_paper_references_bit_identically_to_the_ground() {
        for r in [
            Reference::paper15(),
            Reference::paper18(),
            Reference::hover(0.5),
        ] {
            let d = describe(&r).expect("previewable");
            // Through the wire format, as the vehicle gets it.
            let mut blob = [0u8; common::preview_ref::MAX_BLOB_LEN];
            let n = d.encode(16, &mut blob).expect("fits");
            let d = PreviewReference::parse(&blob[..n]).expect("parses");
            for i in -2000..=110_000 {
                let t = f64::from(i) * 1e-3;
                let want = r.sample(t);
                let got = d.sample(t);
                for (g, w) in got.iter().zip([want.x, want.y, want.z]) {
                    assert_eq!(g.map(f64::to_bits), w.map(f64::to_bits), "t = {t}");
                }
            }
        }
    }

    #[test]
    fn other_signals_are_not_previewable() {
        let mut r = Reference::paper15();
        r.y = Signal::product(vec![
            Signal::Rise { t0: 1.0, p: 1.0 },
            Signal::constant(1.0),
        ]);
        let e = describe(&r).expect_err("a rise");
        assert!(e.contains("reference.y") && e.contains("rise"), "{e}");
        let mut r = Reference::paper15();
        r.z = Signal::product(vec![Signal::constant(1.0); 4]);
        assert!(describe(&r).expect_err("4 factors").contains("bounds"));
    }
}
