//! Containers shared by the integration tests of seam-formats.

#![allow(dead_code)]

use seam_formats::dense_grid::{self, Samples};
use seam_formats::{Aabb, Compression, Manifest, SectionOptions, Tag};

/// An extra optional section the dense-grid view does not know.
pub(crate) const EXTRA: Tag = Tag::new("extra");

/// A small but real dense grid (a sphere's distance on 9×7×5 nodes) plus an unknown
/// optional section, with every section stored with `compression`.
pub(crate) fn sample_grid(compression: Compression) -> Vec<u8> {
    let domain = Aabb::new([-1.0, -0.75, -0.5], [1.0, 0.75, 0.5]);
    let nodes = [9u32, 7, 5];
    let mut samples = Vec::new();
    for k in 0..nodes[2] {
        for j in 0..nodes[1] {
            for i in 0..nodes[0] {
                let p = [
                    -1.0 + 0.25 * f64::from(i),
                    -0.75 + 0.25 * f64::from(j),
                    -0.5 + 0.25 * f64::from(k),
                ];
                samples.push(((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 0.6) as f32);
            }
        }
    }
    let mut manifest = Manifest::new("dense-grid");
    manifest.parameters.insert("shape".into(), "sphere".into());
    let options = SectionOptions::RAW.with_compression(compression);
    let mut w =
        dense_grid::writer(domain, nodes, Samples::F32(&samples), &manifest, options).unwrap();
    w.add_owned(EXTRA, vec![[1u16, 2]; 5], options).unwrap();
    w.to_bytes().unwrap()
}
