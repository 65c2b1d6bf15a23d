//! Where a finger pad touches an object, and through which face.
//!
//! A pad is a thin plate in the gripper-base frame: zero thickness along the closing axis x,
//! half extents `half_width` across (y) and `half_length` along the finger (z). Its working
//! face looks along the closing direction (+x for finger A, −x for finger B). The object is
//! its support extents along the gripper-base axes around its centre (an upright box or
//! cylinder seen in that frame).
//!
//! The contact normal is the axis of least overlap (the separating-axis rule), so a pad that
//! comes down on the object's top presses the top face by the small amount it overlaps
//! vertically, instead of counting the whole distance to the side face as a squeeze — the
//! latter gave a 60 g object 200 N in one step and threw it metres away.

use nalgebra::Vector3;

/// Which face of the object a pad presses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Face {
    /// The face across the closing axis: a squeeze, the only kind that grips.
    Side,
    /// A face across the pad's width (gripper-base y).
    Across,
    /// A face along the finger (gripper-base z): the object's top or bottom for a gripper
    /// pointing down.
    Along,
}

/// One pad–object overlap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PadHit {
    /// Unit normal in the gripper-base frame, pointing from the pad into the object (the
    /// direction of the normal force on the object).
    pub(crate) normal: Vector3<f64>,
    /// Overlap along the normal, m (> 0).
    pub(crate) depth: f64,
    /// Which face.
    pub(crate) face: Face,
}

/// The overlap of a pad at `pad` whose working face looks along `facing`·x (`facing` = +1 for
/// finger A, −1 for finger B) with an object centred at `centre` with half extents `half`
/// along the gripper-base axes; `pad_half` = (half width across y, half length along z), m.
/// `None` when they do not overlap.
pub(crate) fn pad_hit(
    pad: &Vector3<f64>,
    facing: f64,
    centre: &Vector3<f64>,
    half: &Vector3<f64>,
    pad_half: (f64, f64),
) -> Option<PadHit> {
    let d = centre - pad;
    let overlap_x = half.x - d.x.abs();
    let overlap_y = half.y + pad_half.0 - d.y.abs();
    let overlap_z = half.z + pad_half.1 - d.z.abs();
    if overlap_x <= 0.0 || overlap_y <= 0.0 || overlap_z <= 0.0 {
        return None;
    }
    let sign = |v: f64| if v >= 0.0 { 1.0 } else { -1.0 };
    let mut best = PadHit {
        normal: Vector3::new(0.0, sign(d.y), 0.0),
        depth: overlap_y,
        face: Face::Across,
    };
    if overlap_z < best.depth {
        best = PadHit {
            normal: Vector3::new(0.0, 0.0, sign(d.z)),
            depth: overlap_z,
            face: Face::Along,
        };
    }
    // The working face can only push the object ahead of it.
    if facing * d.x > 0.0 && overlap_x < best.depth {
        best = PadHit {
            normal: Vector3::new(facing, 0.0, 0.0),
            depth: overlap_x,
            face: Face::Side,
        };
    }
    Some(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HALF: Vector3<f64> = Vector3::new(0.022, 0.022, 0.0325);
    const PAD: (f64, f64) = (0.012, 0.012);

    #[test]
    fn a_pad_beside_the_object_squeezes_by_its_depth() {
        let pad = Vector3::new(-0.021, 0.0, 0.0);
        let hit = pad_hit(&pad, 1.0, &Vector3::zeros(), &HALF, PAD).expect("overlap");
        assert_eq!(hit.face, Face::Side);
        assert!((hit.depth - 0.001).abs() < 1e-12, "{hit:?}");
        assert_eq!(hit.normal, Vector3::x());
    }

    #[test]
    fn a_pad_coming_down_on_the_top_presses_the_top_face() {
        // 12 mm inside the side face but only 0.1 mm into the top (the gripper's z points
        // down, so the object's centre is at +z from a pad above it).
        let pad = Vector3::new(-0.010, 0.0, -(0.0325 + 0.012 - 1e-4));
        let hit = pad_hit(&pad, 1.0, &Vector3::zeros(), &HALF, PAD).expect("overlap");
        assert_eq!(hit.face, Face::Along);
        assert!((hit.depth - 1e-4).abs() < 1e-12, "{hit:?}");
        assert_eq!(hit.normal, Vector3::z());
    }

    #[test]
    fn a_pad_past_the_centre_cannot_squeeze_backwards() {
        let pad = Vector3::new(0.005, 0.0, -0.040);
        let hit = pad_hit(&pad, 1.0, &Vector3::zeros(), &HALF, PAD).expect("overlap");
        assert_ne!(hit.face, Face::Side);
    }

    #[test]
    fn apart_means_no_contact() {
        let pad = Vector3::new(-0.030, 0.0, 0.0);
        assert!(pad_hit(&pad, 1.0, &Vector3::zeros(), &HALF, PAD).is_none());
        let above = Vector3::new(-0.010, 0.0, -0.050);
        assert!(pad_hit(&above, 1.0, &Vector3::zeros(), &HALF, PAD).is_none());
    }
}
