//! The contact map's cost per frame (`contact.md` §2; issue 23's target: both
//! compartments, 13,440 cells each, ≤ 0.3 ms). Run: `cargo bench --bench contact`.

use divan::{Bencher, black_box};
use kneebench::contact::{ContactMap, ContactModel};
use kneebench::geometry::Pose;

fn main() {
    divan::main();
}

/// A pose of the sweep: flexed, turned and shifted, both condyles touching.
fn pose() -> Pose {
    Pose::from_setting(30.0, 10.0, 5.0, 37.0)
}

/// Both compartments' gap maps into reused buffers (what the screen's picture costs).
#[divan::bench]
fn gap_maps_of_both_compartments(b: Bencher) {
    let m = ContactModel::reference();
    let p = pose();
    let mut map = ContactMap::default();
    b.bench_local(|| {
        m.map_into(black_box(&p), &mut map);
        black_box(map.compartments[0].gaps[0]);
    });
}

/// Both compartments' area, centroid and smallest gap without a map (what every
/// frame of `frames.csv` costs).
#[divan::bench]
fn contact_quantities_of_both_compartments(b: Bencher) {
    let m = ContactModel::reference();
    let p = pose();
    b.bench_local(|| black_box(m.contact(black_box(&p))));
}

/// A whole frame: contact at the pose and at the setting's, centres of pressure and
/// the cross-check.
#[divan::bench]
fn frame_with_truth_and_cross_check(b: Bencher) {
    let m = ContactModel::reference();
    let p = pose();
    let forces = [12.5, 8.25, 4.0, 30.75, 2.5, 41.0];
    b.bench_local(|| black_box(m.frame(Some(&p), Some(&forces), Some(&p))));
}
