//! The one geodetic frame of subsweep: the local tangent plane of the WGS84 ellipsoid at an
//! origin (geodetic → ECEF → ENU), with x = north and y = east, the frame of
//! LOCAL_POSITION_NED. The planner projects lon/lat workspaces with it, the emulator
//! derives GLOBAL_POSITION_INT from it, and the companion places a lon/lat workspace about
//! the vehicle's GPS_GLOBAL_ORIGIN with it.
//!
//! # Accuracy
//! The plane departs from geodesic distances by about d³/(6R²): 0.1 mm at 3 km, 4 mm at
//! 10 km. [`TangentPlane::to_geodetic`] inverts [`TangentPlane::to_local`] to better than a
//! micrometre.
//!
//! # ArduPilot
//! ArduPilot's own `Location::offset` / `get_distance_NE` use a sphere of radius 6 378 100 m
//! scaled by cos(lat) (`LOCATION_SCALING_FACTOR`): its north scale differs from the
//! ellipsoid's by up to 0.7 % (0.36 % at 34°). A vehicle dead-reckoning from its origin
//! (DVL) is where this plane says; one fusing GNSS-like lon/lat (UGPS) keeps its local
//! frame in ArduPilot's scaling. See [`ardupilot_offset_m`].
//!
//! # Units
//! Degrees for latitude/longitude, metres for local coordinates.

use serde::{Deserialize, Serialize};

/// WGS84 semi-major axis, metres.
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// ArduPilot's `RADIUS_OF_EARTH` (AP_Math/definitions.h), metres.
pub const ARDUPILOT_EARTH_RADIUS_M: f64 = 6_378_100.0;

/// First eccentricity squared of WGS84.
pub const fn wgs84_e2() -> f64 {
    WGS84_F * (2.0 - WGS84_F)
}

/// A geodetic position on WGS84, degrees: the origin of a local frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeoOrigin {
    pub lat_deg: f64,
    pub lon_deg: f64,
}

impl GeoOrigin {
    /// Latitude in [-90, 90] and longitude in [-180, 180], both finite.
    pub fn is_valid(&self) -> bool {
        self.lat_deg.is_finite()
            && self.lon_deg.is_finite()
            && (-90.0..=90.0).contains(&self.lat_deg)
            && (-180.0..=180.0).contains(&self.lon_deg)
    }

    /// The origin as MAVLink carries it (GPS_GLOBAL_ORIGIN, SET_GPS_GLOBAL_ORIGIN):
    /// degrees × 10⁷, rounded.
    pub fn to_e7(&self) -> (i32, i32) {
        (deg_to_e7(self.lat_deg), deg_to_e7(self.lon_deg))
    }

    /// From degrees × 10⁷ (GPS_GLOBAL_ORIGIN's `latitude`, `longitude`).
    pub fn from_e7(lat_e7: i32, lon_e7: i32) -> Self {
        Self {
            lat_deg: lat_e7 as f64 / 1e7,
            lon_deg: lon_e7 as f64 / 1e7,
        }
    }

    /// The origin rounded to MAVLink's 10⁻⁷ degree (about 1.1 cm), as a vehicle stores it.
    pub fn quantized_e7(&self) -> Self {
        let (lat, lon) = self.to_e7();
        Self::from_e7(lat, lon)
    }
}

impl std::fmt::Display for GeoOrigin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "lat {:.7}, lon {:.7}", self.lat_deg, self.lon_deg)
    }
}

impl std::str::FromStr for GeoOrigin {
    type Err = String;
    /// Parses `LAT,LON` in degrees (the `--origin` flag of every binary).
    fn from_str(s: &str) -> Result<Self, String> {
        let (lat, lon) = s
            .split_once(',')
            .ok_or_else(|| format!("expected LAT,LON in degrees, got {s:?}"))?;
        let num = |t: &str, what: &str| -> Result<f64, String> {
            t.trim()
                .parse::<f64>()
                .map_err(|_| format!("{what} {t:?} is not a number"))
        };
        let o = GeoOrigin {
            lat_deg: num(lat, "latitude")?,
            lon_deg: num(lon, "longitude")?,
        };
        if !o.is_valid() {
            return Err(format!(
                "latitude must be in [-90, 90] and longitude in [-180, 180], got {}, {}",
                o.lat_deg, o.lon_deg
            ));
        }
        Ok(o)
    }
}

/// Degrees → degrees × 10⁷, rounded (MAVLink's `int32` lat/lon fields).
pub fn deg_to_e7(deg: f64) -> i32 {
    (deg * 1e7).round() as i32
}

/// Geodetic (degrees, height metres) → Earth-centred Earth-fixed, metres.
pub fn ecef(lat_deg: f64, lon_deg: f64, h_m: f64) -> [f64; 3] {
    let (lat, lon) = (lat_deg.to_radians(), lon_deg.to_radians());
    let e2 = wgs84_e2();
    let n = WGS84_A_M / (1.0 - e2 * lat.sin().powi(2)).sqrt();
    [
        (n + h_m) * lat.cos() * lon.cos(),
        (n + h_m) * lat.cos() * lon.sin(),
        (n * (1.0 - e2) + h_m) * lat.sin(),
    ]
}

/// ECEF → geodetic (lat degrees, lon degrees, height metres), by fixed-point iteration
/// (machine precision in a few steps near the surface).
pub fn geodetic(p: [f64; 3]) -> (f64, f64, f64) {
    let e2 = wgs84_e2();
    let lon = p[1].atan2(p[0]);
    let r = p[0].hypot(p[1]);
    let mut lat = p[2].atan2(r * (1.0 - e2));
    let mut h = 0.0;
    for _ in 0..10 {
        let n = WGS84_A_M / (1.0 - e2 * lat.sin().powi(2)).sqrt();
        h = r / lat.cos() - n;
        lat = p[2].atan2(r * (1.0 - e2 * n / (n + h)));
    }
    (lat.to_degrees(), lon.to_degrees(), h)
}

/// The WGS84 tangent plane at an origin: x north, y east, metres; points on the ellipsoid
/// (height 0). Build it once per origin; each conversion is a few multiplications.
#[derive(Debug, Clone, Copy)]
pub struct TangentPlane {
    origin: GeoOrigin,
    origin_ecef: [f64; 3],
    /// Rows east, north, up of the ECEF → ENU rotation.
    enu: [[f64; 3]; 3],
}

impl TangentPlane {
    pub fn new(origin: GeoOrigin) -> Self {
        let (lat, lon) = (origin.lat_deg.to_radians(), origin.lon_deg.to_radians());
        let (sl, cl, sp, cp) = (lon.sin(), lon.cos(), lat.sin(), lat.cos());
        Self {
            origin,
            origin_ecef: ecef(origin.lat_deg, origin.lon_deg, 0.0),
            enu: [
                [-sl, cl, 0.0],
                [-sp * cl, -sp * sl, cp],
                [cp * cl, cp * sl, sp],
            ],
        }
    }

    pub fn origin(&self) -> GeoOrigin {
        self.origin
    }

    /// (lon, lat) in degrees → (north, east) in metres.
    ///
    /// # Examples
    /// ```
    /// use geodesy::{GeoOrigin, TangentPlane};
    /// let tp = TangentPlane::new(GeoOrigin { lat_deg: 50.0, lon_deg: 10.0 });
    /// let [n, e] = tp.to_local(10.0, 50.001);
    /// assert!((n - 111.23).abs() < 0.01 && e.abs() < 1e-6); // 0.001° of latitude at 50°
    /// ```
    pub fn to_local(&self, lon_deg: f64, lat_deg: f64) -> [f64; 2] {
        let p = ecef(lat_deg, lon_deg, 0.0);
        let o = self.origin_ecef;
        let d = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
        let dot = |r: [f64; 3]| r[0] * d[0] + r[1] * d[1] + r[2] * d[2];
        [dot(self.enu[1]), dot(self.enu[0])]
    }

    /// Inverse of [`to_local`](Self::to_local): the point on the ellipsoid whose plane
    /// coordinates are (north, east); returns (lon, lat) in degrees.
    pub fn to_geodetic(&self, north_m: f64, east_m: f64) -> (f64, f64) {
        let (o, b) = (self.origin_ecef, self.enu);
        // Start below the plane by the sphere's sag, then correct the height to zero.
        let mut up = -(north_m * north_m + east_m * east_m) / (2.0 * WGS84_A_M);
        let mut out = (self.origin.lon_deg, self.origin.lat_deg);
        for _ in 0..6 {
            let enu = [east_m, north_m, up];
            let q: [f64; 3] = std::array::from_fn(|k| {
                o[k] + b[0][k] * enu[0] + b[1][k] * enu[1] + b[2][k] * enu[2]
            });
            let (lat, lon, h) = geodetic(q);
            out = (lon, lat);
            // Moving along the origin's up changes the height by about cos(angle) ≈ 1 per
            // metre; the horizontal drift this causes is second order and re-solved next step.
            up -= h;
            if h.abs() < 1e-9 {
                let back = self.to_local(lon, lat);
                if (back[0] - north_m).abs() < 1e-9 && (back[1] - east_m).abs() < 1e-9 {
                    break;
                }
            }
        }
        out
    }
}

/// ArduPilot's local offset of `(lon, lat)` from `origin`, (north, east) metres, as
/// `Location::get_distance_NE` computes it (sphere of [`ARDUPILOT_EARTH_RADIUS_M`], east
/// scaled by the cosine of the mean latitude). For comparison only: subsweep uses
/// [`TangentPlane`].
pub fn ardupilot_offset_m(origin: GeoOrigin, lon_deg: f64, lat_deg: f64) -> [f64; 2] {
    let scale = ARDUPILOT_EARTH_RADIUS_M.to_radians() * 1.0;
    let mean_lat = 0.5 * (lat_deg + origin.lat_deg);
    let lon_scale = mean_lat.to_radians().cos().max(0.01);
    let dlon = (lon_deg - origin.lon_deg + 540.0).rem_euclid(360.0) - 180.0;
    [(lat_deg - origin.lat_deg) * scale, dlon * scale * lon_scale]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Metres between two lon/lat positions a few cm apart (local scale at `a`).
    fn gap_m(a: (f64, f64), b: (f64, f64)) -> f64 {
        let tp = TangentPlane::new(GeoOrigin {
            lat_deg: a.1,
            lon_deg: a.0,
        });
        let [n, e] = tp.to_local(b.0, b.1);
        n.hypot(e)
    }

    #[test]
    fn lonlat_to_local_and_back_within_a_centimetre_at_3_km() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut worst_m: f64 = 0.0;
        for _ in 0..2000 {
            let origin = GeoOrigin {
                lat_deg: rng.gen_range(-80.0..80.0),
                lon_deg: rng.gen_range(-180.0..180.0),
            };
            let tp = TangentPlane::new(origin);
            // A point 3 km away in a random direction, taken as lon/lat via the plane
            // itself, then lon/lat → local → lon/lat.
            let b: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
            let p = tp.to_geodetic(3000.0 * b.cos(), 3000.0 * b.sin());
            let [n, e] = tp.to_local(p.0, p.1);
            assert!((n.hypot(e) - 3000.0).abs() < 1e-6, "{n} {e}");
            let back = tp.to_geodetic(n, e);
            worst_m = worst_m.max(gap_m(p, back));
        }
        println!("worst lon/lat → local → lon/lat at 3 km: {worst_m:.3e} m");
        assert!(worst_m < 0.01, "worst round trip {worst_m} m");
        // In fact it is far below a micrometre.
        assert!(worst_m < 1e-6, "worst round trip {worst_m} m");
    }

    #[test]
    fn north_scale_is_the_meridian_radius_not_a_sphere() {
        // 0.01° of latitude at 34° N is 1109.3 m on WGS84 (M = a(1−e²)/(1−e² sin²φ)^{3/2}).
        let o = GeoOrigin {
            lat_deg: 33.995,
            lon_deg: -118.39,
        };
        let tp = TangentPlane::new(o);
        let [n, _] = tp.to_local(-118.39, 34.005);
        let phi = 34.0_f64.to_radians();
        let e2 = wgs84_e2();
        let m = WGS84_A_M * (1.0 - e2) / (1.0 - e2 * phi.sin().powi(2)).powf(1.5);
        assert!((n - m * 0.01_f64.to_radians()).abs() < 1e-3, "{n}");
        // ArduPilot's sphere puts it 4.0 m (0.36 %) further at 34°: the conventions differ.
        let [na, _] = ardupilot_offset_m(o, -118.39, 34.005);
        assert!((na - n - 3.96).abs() < 0.05, "{na} vs {n}");
    }

    #[test]
    fn origin_parses_and_quantizes_like_mavlink() {
        let o: GeoOrigin = "33.81, -118.39".parse().unwrap();
        assert_eq!(o.to_e7(), (338_100_000, -1_183_900_000));
        assert_eq!(o.quantized_e7(), o);
        assert!("95,0".parse::<GeoOrigin>().is_err());
        assert!("33.8".parse::<GeoOrigin>().is_err());
        let q = GeoOrigin {
            lat_deg: 33.810_000_04,
            lon_deg: 0.0,
        }
        .quantized_e7();
        assert_eq!(q.lat_deg, 33.81);
    }
}
