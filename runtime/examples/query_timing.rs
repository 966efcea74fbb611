//! Development: time random queries of an hp-SDF file.
use nalgebra::Point3;
fn main() {
    let path = std::env::args().nth(1).unwrap();
    let sdf = seam_runtime::sdf::HpSdf::open(&path).unwrap();
    let d = sdf.get().domain();
    let mut s = 12345u64;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let frac: f64 = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1.0);
    let pts: Vec<Point3<f64>> = (0..std::env::args()
        .nth(3)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000usize))
        .map(|_| {
            Point3::from([0, 1, 2].map(|a| {
                d.min[a] + 0.3 * (d.max[a] - d.min[a]) + frac * next() * (d.max[a] - d.min[a]) * 0.4
            }))
        })
        .collect();
    let mut acc = 0.0;
    for rep in 0..std::env::args()
        .nth(4)
        .and_then(|s| s.parse().ok())
        .unwrap_or(15usize)
    {
        let t = std::time::Instant::now();
        for p in &pts {
            acc += standalone(sdf.get(), p);
        }
        let v = t.elapsed().as_nanos() as f64 / pts.len() as f64;
        let t = std::time::Instant::now();
        for p in &pts {
            acc += sdf.distance_and_gradient(p).1.x;
        }
        let g = t.elapsed().as_nanos() as f64 / pts.len() as f64;
        println!("rep {rep}: value {v:.1} ns, value+gradient {g:.1} ns");
    }
    println!("{}", acc.signum());
}

/// Standalone copy of the query for inspecting its machine code.
#[inline(never)]
#[allow(dead_code)]
pub fn standalone(s: &seam_runtime::sdf::HpSdfRef<'_>, p: &Point3<f64>) -> f64 {
    s.distance(p)
}
