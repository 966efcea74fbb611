//! Asset kinds: what a container holds.

use std::fmt;

/// The kind of asset a container holds, stored as a `u32` code in the header.
///
/// Codes are assigned once and never reused (docs/format.md lists them). A reader opens a
/// container of a kind it does not know as [`AssetKind::Other`]: the generic container is
/// still readable, only the typed views refuse it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AssetKind {
    /// A dense regular grid of scalar samples with trilinear lookup (code 1).
    DenseGrid,
    /// An hp-adaptive signed distance field, thesis chapter 5 (code 2).
    HpSdf,
    /// A sparse cubic serendipity density map, thesis chapter 7 (code 3).
    DensityMap,
    /// A tetrahedral mesh with its reversible refinement state, thesis chapter 3 (code 4).
    TetMesh,
    /// A code this reader does not know (written by a newer tool).
    Other(u32),
}

impl AssetKind {
    /// The kinds this reader knows.
    pub const KNOWN: [AssetKind; 4] = [
        AssetKind::DenseGrid,
        AssetKind::HpSdf,
        AssetKind::DensityMap,
        AssetKind::TetMesh,
    ];

    /// The code stored in the header.
    ///
    /// ```
    /// use seam_formats::AssetKind;
    /// assert_eq!(AssetKind::DenseGrid.code(), 1);
    /// assert_eq!(AssetKind::from_code(1), AssetKind::DenseGrid);
    /// ```
    pub const fn code(self) -> u32 {
        match self {
            AssetKind::DenseGrid => 1,
            AssetKind::HpSdf => 2,
            AssetKind::DensityMap => 3,
            AssetKind::TetMesh => 4,
            AssetKind::Other(code) => code,
        }
    }

    /// The kind of a header code. Unknown codes become [`AssetKind::Other`].
    pub const fn from_code(code: u32) -> AssetKind {
        match code {
            1 => AssetKind::DenseGrid,
            2 => AssetKind::HpSdf,
            3 => AssetKind::DensityMap,
            4 => AssetKind::TetMesh,
            other => AssetKind::Other(other),
        }
    }

    /// The kind's name as written in manifests and printed by `seam info`, e.g. `dense-grid`.
    /// `None` for kinds this reader does not know.
    pub const fn name(self) -> Option<&'static str> {
        match self {
            AssetKind::DenseGrid => Some("dense-grid"),
            AssetKind::HpSdf => Some("hp-sdf"),
            AssetKind::DensityMap => Some("density-map"),
            AssetKind::TetMesh => Some("tet-mesh"),
            AssetKind::Other(_) => None,
        }
    }

    /// The kind with the given manifest name, if this reader knows it.
    pub fn from_name(name: &str) -> Option<AssetKind> {
        AssetKind::KNOWN
            .into_iter()
            .find(|k| k.name() == Some(name))
    }
}

impl fmt::Display for AssetKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.name() {
            Some(name) => f.write_str(name),
            None => write!(f, "unknown kind (code {})", self.code()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_and_names_round_trip() {
        for kind in AssetKind::KNOWN {
            assert_eq!(AssetKind::from_code(kind.code()), kind);
            let name = kind.name().unwrap();
            assert_eq!(AssetKind::from_name(name), Some(kind));
        }
        assert_eq!(AssetKind::from_code(77), AssetKind::Other(77));
        assert_eq!(AssetKind::from_name("nonsense"), None);
    }
}
