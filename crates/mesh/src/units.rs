//! Length units of mesh files.

/// The length unit of a mesh file's coordinates. Spacings are always metres;
/// coordinates are multiplied by [`Units::scale_to_m`] when read.
///
/// ```
/// use hapticell_mesh::Units;
/// assert_eq!(Units::parse("cm"), Some(Units::Cm));
/// assert_eq!(Units::parse("MM").unwrap().scale_to_m(), 1e-3);
/// assert_eq!(Units::parse("inch"), None);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Units {
    /// Metres (the default).
    #[default]
    M,
    /// Centimetres.
    Cm,
    /// Millimetres.
    Mm,
}

impl Units {
    /// Parses `m`, `cm` or `mm` (case-insensitive; `metre(s)`, `meter(s)`,
    /// `centimetre(s)`... too).
    pub fn parse(s: &str) -> Option<Units> {
        match s.trim().to_ascii_lowercase().as_str() {
            "m" | "metre" | "metres" | "meter" | "meters" => Some(Units::M),
            "cm" | "centimetre" | "centimetres" | "centimeter" | "centimeters" => Some(Units::Cm),
            "mm" | "millimetre" | "millimetres" | "millimeter" | "millimeters" => Some(Units::Mm),
            _ => None,
        }
    }

    /// Metres per file unit: 1, 0.01 or 0.001.
    pub fn scale_to_m(self) -> f64 {
        match self {
            Units::M => 1.0,
            Units::Cm => 0.01,
            Units::Mm => 0.001,
        }
    }

    /// The short name (`"m"`, `"cm"`, `"mm"`).
    pub fn name(self) -> &'static str {
        match self {
            Units::M => "m",
            Units::Cm => "cm",
            Units::Mm => "mm",
        }
    }
}

impl std::fmt::Display for Units {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Units {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Units::parse(s).ok_or_else(|| format!("unknown unit `{s}` (use m, cm or mm)"))
    }
}
