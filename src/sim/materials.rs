//! The material table: every container and substance the simulator knows, with the physical
//! constants the other modules read. One table, so that a number is changed in one place and
//! its source sits next to it.
//!
//! Units: millimetres, grams, seconds; permittivities relative to vacuum; conductivity in S/m;
//! kinematic viscosity in m²/s; angles in degrees.
//!
//! Where a value was not taken from a handbook it says how it was chosen. The polypropylene
//! cup (`pp`) is the one of the authors' 40 real pours and its dimensions were inferred from
//! those recordings (see `docs/sim.md`, "Calibration"): the times at which the free surface
//! crosses each electrode while the cup tilts at 9 deg/s give its radius and the electrode
//! pitch, the resting level of 150 g of water gives the fill height.

use std::fmt;
use std::str::FromStr;

/// The nine containers of the classification task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Container {
    /// A 12 oz paper cup: 0.4 mm board with a PE coating, soft.
    Paper,
    /// An expanded polystyrene cup: nearly air for the field, but 2.6 mm thick.
    Styrofoam,
    /// A straight mug: a thick wall of high permittivity.
    Ceramic,
    /// A slightly tapered glass tumbler.
    Glass,
    /// A turned wooden cup: thick, of low permittivity when dry.
    Wood,
    /// A collapsible-style silicone cup, very soft.
    Silicone,
    /// A clear PET cup with a very thin wall.
    Pet,
    /// The authors' polypropylene cup, the one of the real pours.
    Pp,
    /// A stiff polycarbonate tumbler.
    Pc,
}

/// The nine substances of the classification task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Substance {
    /// Rolled oats: granular, light (bulk 0.35-0.45 g/ml), steep angle of repose.
    Oats,
    /// White vinegar (5 % acetic acid): a conducting liquid, like water.
    Vinegar,
    /// Vegetable oil: an insulating liquid (permittivity 3) that leaves a draining film.
    Oil,
    /// Honey: a very viscous liquid, weakly conducting.
    Honey,
    /// Corn starch: a cohesive powder.
    Starch,
    /// White rice: granular; one of the real pours' substances.
    Rice,
    /// Lentils: granular; one of the real pours' substances.
    Lentils,
    /// Granulated sugar: granular.
    Sugar,
    /// Tap water: a conducting liquid; one of the real pours' substances.
    Water,
}

/// Geometry and wall of a container. Radii are outer radii; the content sees the inner ones
/// (outer minus the wall).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContainerSpec {
    /// Outer radius at the bottom, mm.
    pub r_bottom_mm: f64,
    /// Outer radius at the rim, mm (equal to `r_bottom_mm` for a cylinder).
    pub r_top_mm: f64,
    /// Outer height, mm.
    pub height_mm: f64,
    /// Wall thickness, mm (the bottom is taken as thick as the wall).
    pub wall_mm: f64,
    /// Relative permittivity of the wall at the sensor's frequency (about 0.5 MHz).
    pub permittivity: f64,
    /// Diametral stiffness of the wall under the jaws, N/mm (how much the gripper squeezes it).
    pub stiffness_n_per_mm: f64,
    /// Height of the middle electrode's centre above the outer bottom in a nominal grasp, mm.
    pub grasp_height_mm: f64,
}

/// How a substance moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Flow {
    /// A liquid: level free surface, weir outflow at the lip.
    Liquid {
        /// Kinematic viscosity, m²/s.
        viscosity_m2_s: f64,
        /// Mass left as a film on the wall when the cup empties, g per 150 g poured.
        film_g: f64,
        /// Part of the film that never drains within a pour, g.
        film_residual_g: f64,
        /// Time constant of the film's drainage, s.
        film_drain_s: f64,
    },
    /// A granular medium: the surface holds a slope up to the angle of repose, then avalanches.
    Granular {
        /// Static angle of repose: the slope at which an avalanche starts, deg.
        repose_static_deg: f64,
        /// Dynamic angle of repose: the slope an avalanche relaxes to, deg.
        repose_dynamic_deg: f64,
        /// Standard deviation of the static angle from one avalanche to the next, deg.
        repose_jitter_deg: f64,
        /// Characteristic grain size, mm (Beverloo's empty annulus at the lip).
        grain_mm: f64,
        /// Wall friction angle on plastics, deg: the angle the bed holds once it rests on the
        /// pouring-side wall.
        wall_friction_deg: f64,
        /// Inclination of the pouring-side wall below the horizontal beyond which the bed
        /// slides out over it as a block, deg.
        slide_deg: f64,
    },
}

/// Physical constants of a substance (bulk values for granular media).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SubstanceSpec {
    /// Density, g/ml (bulk density, voids included, for granular media).
    pub density_g_ml: f64,
    /// Relative permittivity at the sensor's frequency (bulk, voids included).
    pub permittivity: f64,
    /// Electrical conductivity, S/m.
    pub conductivity_s_m: f64,
    /// Flow behaviour.
    pub flow: Flow,
}

impl Container {
    /// All containers, in the order of the task's class list.
    pub const ALL: [Container; 9] = [
        Container::Paper,
        Container::Styrofoam,
        Container::Ceramic,
        Container::Glass,
        Container::Wood,
        Container::Silicone,
        Container::Pet,
        Container::Pp,
        Container::Pc,
    ];

    /// Lower-case name as used in `meta.json` (`pp`, `pet`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Container::Paper => "paper",
            Container::Styrofoam => "styrofoam",
            Container::Ceramic => "ceramic",
            Container::Glass => "glass",
            Container::Wood => "wood",
            Container::Silicone => "silicone",
            Container::Pet => "pet",
            Container::Pp => "pp",
            Container::Pc => "pc",
        }
    }

    /// Position in [`Container::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The container's constants.
    pub fn spec(self) -> &'static ContainerSpec {
        &CONTAINERS[self.index()]
    }
}

impl Substance {
    /// All substances, in the order of the task's class list.
    pub const ALL: [Substance; 9] = [
        Substance::Oats,
        Substance::Vinegar,
        Substance::Oil,
        Substance::Honey,
        Substance::Starch,
        Substance::Rice,
        Substance::Lentils,
        Substance::Sugar,
        Substance::Water,
    ];

    /// Lower-case name as in the real dataset (`water`, `rice`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Substance::Oats => "oats",
            Substance::Vinegar => "vinegar",
            Substance::Oil => "oil",
            Substance::Honey => "honey",
            Substance::Starch => "starch",
            Substance::Rice => "rice",
            Substance::Lentils => "lentils",
            Substance::Sugar => "sugar",
            Substance::Water => "water",
        }
    }

    /// Position in [`Substance::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The substance's constants.
    pub fn spec(self) -> &'static SubstanceSpec {
        &SUBSTANCES[self.index()]
    }

    /// Whether it is a granular medium.
    pub fn is_granular(self) -> bool {
        matches!(self.spec().flow, Flow::Granular { .. })
    }
}

/// An unknown name, with the names that would have been accepted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} `{name}` (known: {known})")]
pub struct UnknownName {
    /// `container` or `substance`.
    pub what: &'static str,
    /// The name given.
    pub name: String,
    /// The accepted names, comma-separated.
    pub known: String,
}

impl FromStr for Container {
    type Err = UnknownName;
    /// The lower-case name; case is ignored.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Container::ALL
            .into_iter()
            .find(|c| c.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| UnknownName {
                what: "container",
                name: s.to_owned(),
                known: Container::ALL.map(Container::name).join(", "),
            })
    }
}

impl FromStr for Substance {
    type Err = UnknownName;
    /// The lower-case name; case is ignored.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Substance::ALL
            .into_iter()
            .find(|c| c.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| UnknownName {
                what: "substance",
                name: s.to_owned(),
                known: Substance::ALL.map(Substance::name).join(", "),
            })
    }
}

impl fmt::Display for Container {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl fmt::Display for Substance {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Containers, in [`Container::ALL`] order.
///
/// Every container is narrower than the gripper's 90 mm stroke over the electrodes' span.
/// Permittivities at ~1 MHz from standard tables (paperboard 2-3.5, expanded polystyrene
/// 1.02-1.1, porcelain/stoneware 5-7, soda-lime glass 6-7.5, dry wood across the grain 2-3,
/// silicone rubber 2.9-3.5, PET 3.0-3.4, PP 2.2-2.3, PC 2.9-3.0). Stiffnesses are order-of-
/// magnitude figures for squeezing the empty vessel across its diameter: thin-walled paper,
/// PET and PP cups and the silicone cup (stiffened by their content) give way by millimetres
/// under a 10 N grip, the rigid
/// ones (ceramic, glass, wood, polycarbonate tumbler) by hundredths of a millimetre.
static CONTAINERS: [ContainerSpec; 9] = [
    // paper: 12 oz paper cup, 0.4 mm board + PE coating.
    ContainerSpec {
        r_bottom_mm: 27.0,
        r_top_mm: 40.0,
        height_mm: 110.0,
        wall_mm: 0.45,
        permittivity: 2.6,
        stiffness_n_per_mm: 2.5,
        grasp_height_mm: 52.0,
    },
    // styrofoam: expanded polystyrene cup, nearly air for the field but 2.6 mm thick.
    ContainerSpec {
        r_bottom_mm: 28.0,
        r_top_mm: 40.0,
        height_mm: 105.0,
        wall_mm: 2.6,
        permittivity: 1.06,
        stiffness_n_per_mm: 3.0,
        grasp_height_mm: 52.0,
    },
    // ceramic: straight mug, thick wall with a high permittivity.
    ContainerSpec {
        r_bottom_mm: 41.0,
        r_top_mm: 41.0,
        height_mm: 95.0,
        wall_mm: 5.5,
        permittivity: 6.0,
        stiffness_n_per_mm: 1000.0,
        grasp_height_mm: 50.0,
    },
    // glass: tumbler, slightly tapered.
    ContainerSpec {
        r_bottom_mm: 33.0,
        r_top_mm: 37.0,
        height_mm: 100.0,
        wall_mm: 3.0,
        permittivity: 6.5,
        stiffness_n_per_mm: 1000.0,
        grasp_height_mm: 52.0,
    },
    // wood: turned wooden cup, thick, low permittivity when dry.
    ContainerSpec {
        r_bottom_mm: 40.0,
        r_top_mm: 40.0,
        height_mm: 90.0,
        wall_mm: 6.0,
        permittivity: 2.4,
        stiffness_n_per_mm: 400.0,
        grasp_height_mm: 47.0,
    },
    // silicone: collapsible-style cup, very soft.
    ContainerSpec {
        r_bottom_mm: 30.0,
        r_top_mm: 37.0,
        height_mm: 95.0,
        wall_mm: 2.2,
        permittivity: 3.1,
        stiffness_n_per_mm: 1.5,
        grasp_height_mm: 50.0,
    },
    // pet: clear PET cup, very thin wall.
    ContainerSpec {
        r_bottom_mm: 29.0,
        r_top_mm: 40.0,
        height_mm: 115.0,
        wall_mm: 0.3,
        permittivity: 3.2,
        stiffness_n_per_mm: 2.5,
        grasp_height_mm: 55.0,
    },
    // pp: the authors' polypropylene cup (dimensions inferred from the real pours; the grasp
    // height puts the 150 g water level 40 % up the middle electrode, as recorded).
    ContainerSpec {
        r_bottom_mm: 29.5,
        r_top_mm: 33.5,
        height_mm: 112.0,
        wall_mm: 0.5,
        permittivity: 2.25,
        stiffness_n_per_mm: 4.0,
        grasp_height_mm: 57.5,
    },
    // pc: polycarbonate tumbler, stiff.
    ContainerSpec {
        r_bottom_mm: 34.0,
        r_top_mm: 38.0,
        height_mm: 100.0,
        wall_mm: 2.2,
        permittivity: 2.9,
        stiffness_n_per_mm: 60.0,
        grasp_height_mm: 52.0,
    },
];

/// Substances, in [`Substance::ALL`] order.
///
/// Densities: handbook values (water 1.00, white vinegar 1.01, vegetable oil 0.92, honey 1.42);
/// bulk densities of the granular media as poured (rolled oats 0.35-0.45, corn starch
/// 0.5-0.6, white rice 0.78-0.9, lentils 0.77-0.85, granulated sugar 0.8-0.9); rice and
/// lentils sit at the top of their ranges because that is what the resting levels of the
/// real 150 g fills say.
///
/// Permittivities: water 80, vinegar (5 % acetic acid) 78, honey about 18 at MHz (its 17 %
/// water), vegetable oil 3.0. Bulk values of the granular media follow the grains' own
/// permittivity (starchy grains at 12-14 % moisture: 4-5) diluted by the voids; rice, lentils
/// and oil keep the ratio of their count changes in the real pours (rice 38, lentils 28, oil
/// 25 counts on a fully covered electrode): the electrode model makes the change nearly
/// proportional to (permittivity - 1) for such small contrasts.
///
/// Conductivities: tap water 0.005-0.08 S/m (0.05 taken), white vinegar 0.1-0.3 S/m (0.2),
/// honey about 1e-3 S/m undiluted, oils and dry grains insulating. What matters is the charge
/// relaxation time permittivity * eps0 / conductivity against the sensor's period (see
/// `electrodes.rs`): both water and vinegar relax in nanoseconds, so they act as conductors,
/// vinegar slightly more so.
///
/// Flow: water and vinegar 1 mm²/s; vegetable oil about 55 mPa s (6e-5 m²/s); honey 4-10 Pa s
/// (4e-3 m²/s taken). Film masses and drain times from the real oil pours (about 15 g trickle
/// out over 10 s after the bulk, about 2 g stay) and a few grams for honey-like films
/// (scaled by viscosity); water films are negligible on PP. Angles of repose: rice 32-38,
/// lentils 25-32, sugar 30-35, rolled oats 40-45, corn starch (cohesive) 45-50; the dynamic
/// angle a few degrees lower; the starting angles of rice and lentils were set so that the
/// tilt at which the bed first moves and the tilt at which grains first reach the lip match the
/// real pours. Wall friction on plastics 15-25 deg for smooth grains, more for powders.
static SUBSTANCES: [SubstanceSpec; 9] = [
    // oats
    SubstanceSpec {
        density_g_ml: 0.40,
        permittivity: 1.9,
        conductivity_s_m: 1e-7,
        flow: Flow::Granular {
            repose_static_deg: 44.0,
            repose_dynamic_deg: 38.0,
            repose_jitter_deg: 3.0,
            grain_mm: 6.0,
            wall_friction_deg: 30.0,
            slide_deg: 14.0,
        },
    },
    // vinegar
    SubstanceSpec {
        density_g_ml: 1.01,
        permittivity: 78.0,
        conductivity_s_m: 0.2,
        flow: Flow::Liquid {
            viscosity_m2_s: 1.0e-6,
            film_g: 0.3,
            film_residual_g: 0.0,
            film_drain_s: 0.3,
        },
    },
    // oil
    SubstanceSpec {
        density_g_ml: 0.92,
        permittivity: 3.0,
        conductivity_s_m: 1e-11,
        flow: Flow::Liquid {
            viscosity_m2_s: 6.0e-5,
            film_g: 17.0,
            film_residual_g: 1.2,
            film_drain_s: 3.2,
        },
    },
    // honey
    SubstanceSpec {
        density_g_ml: 1.42,
        permittivity: 18.0,
        conductivity_s_m: 1e-3,
        flow: Flow::Liquid {
            viscosity_m2_s: 4.0e-3,
            film_g: 30.0,
            film_residual_g: 8.0,
            film_drain_s: 12.0,
        },
    },
    // starch
    SubstanceSpec {
        density_g_ml: 0.55,
        permittivity: 2.2,
        conductivity_s_m: 1e-7,
        flow: Flow::Granular {
            repose_static_deg: 50.0,
            repose_dynamic_deg: 42.0,
            repose_jitter_deg: 5.0,
            grain_mm: 0.5,
            wall_friction_deg: 36.0,
            slide_deg: 20.0,
        },
    },
    // rice
    SubstanceSpec {
        density_g_ml: 0.86,
        permittivity: 4.1,
        conductivity_s_m: 1e-7,
        flow: Flow::Granular {
            repose_static_deg: 43.0,
            repose_dynamic_deg: 41.0,
            repose_jitter_deg: 0.7,
            grain_mm: 2.5,
            wall_friction_deg: 27.0,
            slide_deg: 12.0,
        },
    },
    // lentils
    SubstanceSpec {
        density_g_ml: 0.84,
        permittivity: 3.3,
        conductivity_s_m: 1e-7,
        flow: Flow::Granular {
            repose_static_deg: 36.0,
            repose_dynamic_deg: 34.0,
            repose_jitter_deg: 0.7,
            grain_mm: 5.0,
            wall_friction_deg: 22.0,
            slide_deg: 15.0,
        },
    },
    // sugar
    SubstanceSpec {
        density_g_ml: 0.85,
        permittivity: 2.6,
        conductivity_s_m: 1e-7,
        flow: Flow::Granular {
            repose_static_deg: 35.0,
            repose_dynamic_deg: 31.0,
            repose_jitter_deg: 1.0,
            grain_mm: 0.6,
            wall_friction_deg: 28.0,
            slide_deg: 12.0,
        },
    },
    // water
    SubstanceSpec {
        density_g_ml: 1.00,
        permittivity: 80.0,
        conductivity_s_m: 0.05,
        flow: Flow::Liquid {
            viscosity_m2_s: 1.0e-6,
            film_g: 0.3,
            film_residual_g: 0.0,
            film_drain_s: 0.3,
        },
    },
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_are_lower_case() {
        for c in Container::ALL {
            assert_eq!(c.name().parse::<Container>().unwrap(), c);
            assert_eq!(c.name(), c.name().to_lowercase());
            assert_eq!(Container::ALL[c.index()], c);
        }
        for s in Substance::ALL {
            assert_eq!(s.name().parse::<Substance>().unwrap(), s);
            assert_eq!(Substance::ALL[s.index()], s);
        }
        assert_eq!("PP".parse::<Container>().unwrap(), Container::Pp);
        let e = "tea".parse::<Substance>().unwrap_err().to_string();
        assert!(e.contains("`tea`") && e.contains("water"), "{e}");
    }

    #[test]
    fn table_is_physical() {
        for c in Container::ALL {
            let s = c.spec();
            assert!(s.r_top_mm >= s.r_bottom_mm && s.r_bottom_mm > s.wall_mm);
            assert!(2.0 * s.r_top_mm < 90.0, "{c} wider than the gripper");
            assert!(s.permittivity >= 1.0 && s.stiffness_n_per_mm > 0.0);
            assert!(s.grasp_height_mm > 20.0 && s.grasp_height_mm < s.height_mm);
        }
        for s in Substance::ALL {
            let p = s.spec();
            assert!(p.density_g_ml > 0.1 && p.permittivity >= 1.0);
            if let Flow::Granular {
                repose_static_deg,
                repose_dynamic_deg,
                ..
            } = p.flow
            {
                assert!(repose_static_deg > repose_dynamic_deg);
            }
        }
    }
}
