//! Scene layouts for the detect-and-verify test sets (docs/synthesis.md, "Layouts"):
//! `tabletop` (3-6 different parts on a table, some touching, PrimeSense VGA camera),
//! `pile` (8-14 parts dropped one by one onto the current height map of a tray, repeats of
//! the same part, leaning on and hiding each other, T-LESS 720x540 camera) and `empty`
//! (the table, or an empty tray, alone). [`Layout::Default`] is [`super::compose`]'s
//! T-LESS-style scene. Every layout is a pure function of the RNG.

use super::{
    finish, pick_weighted, place, rest_on_table, resting_rotations, Distractor, Footprint, Placed,
    Scene, SceneConfig, Table,
};
use dcspose_vision::geometry::{Intrinsics, Pose};
use dcspose_vision::mesh::primitives::cuboid;
use dcspose_vision::mesh::Mesh;
use glam::{DMat3, DVec2, DVec3, Vec3};
use rand::Rng;

/// How a scene is laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// [`super::compose`]: 3-8 objects (up to 2 of a kind) and 2-7 distractors.
    Default,
    /// 3-6 different parts, about half of them placed against another one, 0-2 distractors.
    Tabletop,
    /// 8-14 parts of 1-3 kinds dropped into a tray, resting on each other.
    Pile,
    /// No parts: the table alone or an empty tray.
    Empty,
}

impl std::str::FromStr for Layout {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "default" => Ok(Self::Default),
            "tabletop" => Ok(Self::Tabletop),
            "pile" => Ok(Self::Pile),
            "empty" => Ok(Self::Empty),
            _ => Err(format!(
                "unknown layout {s:?} (expected default, tabletop, pile or empty)"
            )),
        }
    }
}

/// Half side (mm) of the pile's tray floor.
pub const TRAY_HALF_MM: f64 = 180.0;
/// Height (mm) of the tray walls.
pub const TRAY_WALL_MM: f64 = 45.0;
/// Height-map cell (mm) of the pile.
const CELL_MM: f64 = 2.0;

impl Layout {
    /// The camera ranges of the layout.
    pub fn config(self) -> SceneConfig {
        match self {
            Self::Default => SceneConfig::default(),
            Self::Tabletop => SceneConfig {
                objects: (3, 6),
                distractors: (0, 2),
                place_radius_mm: 110.0,
                distance_mm: (550.0, 900.0),
                elevation_deg: (40.0, 80.0),
                max_instances: 1,
            },
            Self::Pile | Self::Empty => SceneConfig {
                objects: (8, 14),
                distractors: (0, 0),
                place_radius_mm: TRAY_HALF_MM,
                distance_mm: (650.0, 900.0),
                elevation_deg: (60.0, 88.0),
                max_instances: 14,
            },
        }
    }

    /// The layout's camera: PrimeSense VGA (fx 570) for the table layouts, the T-LESS
    /// BOP test camera (720x540, fx 1075) for piles and empty trays.
    pub fn camera(self) -> Intrinsics {
        match self {
            Self::Default | Self::Tabletop => Intrinsics::new(570.0, 570.0, 319.5, 239.5, 640, 480),
            Self::Pile | Self::Empty => Intrinsics::new(1075.0, 1075.0, 359.5, 269.5, 720, 540),
        }
    }

    /// Composes one scene of this layout from `models`.
    pub fn compose<R: Rng + ?Sized>(self, models: &[&Mesh], rng: &mut R) -> Scene {
        let cfg = self.config();
        match self {
            Self::Default => super::compose(models, &cfg, rng),
            Self::Tabletop => tabletop(models, &cfg, rng),
            Self::Pile => pile(models, &cfg, rng),
            Self::Empty => {
                let distractors = if rng.random_bool(0.5) {
                    tray(rng)
                } else {
                    Vec::new()
                };
                finish(Vec::new(), distractors, rng)
            }
        }
    }
}

/// Tabletop: distinct parts; after the first, each is placed touching a random earlier
/// one with probability one half (slid outwards from it until it no longer overlaps).
fn tabletop<R: Rng + ?Sized>(models: &[&Mesh], cfg: &SceneConfig, rng: &mut R) -> Scene {
    let n = rng
        .random_range(cfg.objects.0..=cfg.objects.1)
        .min(models.len());
    // A random subset of distinct models.
    let mut order: Vec<usize> = (0..models.len()).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    let mut table = Table::default();
    for &m in order.iter().take(n) {
        let taken = &table.taken;
        let touching = !taken.is_empty() && rng.random_bool(0.5);
        let placed = if touching {
            let anchor = taken[rng.random_range(0..taken.len())].centre;
            place_against(rng, models[m], anchor, taken)
        } else {
            place(rng, models[m], (0.0, cfg.place_radius_mm), taken)
        };
        if let Some(at) = placed {
            table.put(rng, m, at);
        }
    }
    table.finish(rng, cfg, (0.8, 2.0))
}

/// Places `mesh` in a stable rest against the part whose footprint centre is `anchor`:
/// from the anchor outwards along a random direction in 1 mm steps to the first free spot.
fn place_against<R: Rng + ?Sized>(
    rng: &mut R,
    mesh: &Mesh,
    anchor: DVec2,
    taken: &[Footprint],
) -> Option<(Pose, Footprint)> {
    let rests = resting_rotations(mesh);
    let weights: Vec<f64> = rests.iter().map(|r| r.1).collect();
    let (rest, _) = rests[pick_weighted(rng, &weights)];
    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
    let dir = rng.random_range(0.0..std::f64::consts::TAU);
    let (_, local) = rest_on_table(mesh, rest, DVec2::ZERO);
    let (s, c) = yaw.sin_cos();
    let m = local.centre;
    let off = DVec2::new(c * m.x - s * m.y, s * m.x + c * m.y);
    for step in 0..400 {
        let centre = anchor + DVec2::new(dir.cos(), dir.sin()) * step as f64;
        let foot = Footprint {
            centre,
            half: local.half,
            angle: yaw,
        };
        if taken.iter().any(|t| t.overlaps(&foot, 0.0)) {
            continue;
        }
        let (pose, _) = rest_on_table(mesh, DMat3::from_rotation_z(yaw) * rest, centre - off);
        return Some((pose, foot));
    }
    None
}

/// Points on the surface of `mesh` (vertices and area-weighted samples inside faces,
/// about one per 4 mm^2, at most 6,000), model frame.
fn surface_points<R: Rng + ?Sized>(mesh: &Mesh, rng: &mut R) -> Vec<DVec3> {
    let mut pts: Vec<DVec3> = mesh.vertices.iter().map(|v| v.as_dvec3()).collect();
    let areas: Vec<f64> = mesh
        .faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| mesh.vertices[i as usize].as_dvec3());
            0.5 * (b - a).cross(c - a).length()
        })
        .collect();
    let cum: Vec<f64> = areas
        .iter()
        .scan(0.0, |acc, a| {
            *acc += a;
            Some(*acc)
        })
        .collect();
    let total = cum.last().copied().unwrap_or(0.0);
    let n = ((total / 4.0) as usize).min(6000);
    for _ in 0..n {
        let x = rng.random::<f64>() * total;
        let fi = cum.partition_point(|&c| c <= x).min(mesh.faces.len() - 1);
        let f = mesh.faces[fi];
        let [a, b, c] = f.map(|i| mesh.vertices[i as usize].as_dvec3());
        let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        pts.push(a + (b - a) * u + (c - a) * v);
    }
    pts
}

/// A height map over the tray floor.
struct HeightMap {
    n: usize,
    h: Vec<f64>,
}

impl HeightMap {
    fn new() -> Self {
        let n = (2.0 * TRAY_HALF_MM / CELL_MM).ceil() as usize;
        Self {
            n,
            h: vec![0.0; n * n],
        }
    }

    /// The points `pts` (the part turned onto its face, model origin at 0) shifted by
    /// `at`: tilted about their centre to the least-squares plane of the heights under
    /// them (at most [`PILE_TILT_DEG`]), then lowered until their lowest point touches.
    fn settle(&self, pts: &[DVec3], at: DVec2) -> Rest {
        let com0 = pts.iter().sum::<DVec3>() / pts.len().max(1) as f64;
        // The plane h = a x + b y + c under the footprint (normal equations, x and y
        // about the centre).
        let (mut sxx, mut sxy, mut syy, mut sxh, mut syh, mut n) =
            (0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0f64);
        for p in pts {
            let Some(c) = self.cell(p.truncate() + at) else {
                continue;
            };
            let (x, y, h) = (p.x - com0.x, p.y - com0.y, self.h[c]);
            (sxx, sxy, syy) = (sxx + x * x, sxy + x * y, syy + y * y);
            (sxh, syh, n) = (sxh + x * h, syh + y * h, n + 1.0);
        }
        let det = sxx * syy - sxy * sxy;
        let (ga, gb) = if det.abs() > 1e-9 && n > 2.0 {
            // x and y are centred, so the slopes do not involve the mean height.
            ((syy * sxh - sxy * syh) / det, (sxx * syh - sxy * sxh) / det)
        } else {
            (0.0, 0.0)
        };
        let up = DVec3::new(-ga, -gb, 1.0).normalize();
        let max_tilt = PILE_TILT_DEG.to_radians();
        let angle = up.z.clamp(-1.0, 1.0).acos().min(max_tilt);
        let axis = DVec3::Z.cross(up);
        let tilt = if axis.length() > 1e-9 {
            DMat3::from_axis_angle(axis.normalize(), angle)
        } else {
            DMat3::IDENTITY
        };
        let lifted: Vec<DVec3> = pts
            .iter()
            .map(|p| tilt * (*p - com0) + com0 + at.extend(0.0))
            .collect();
        let lowest = lifted.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        let z = lifted
            .iter()
            .filter_map(|p| Some(self.h[self.cell(p.truncate())?] - p.z))
            .fold(-lowest, f64::max);
        let on_floor = z <= -lowest + 0.5;
        let pts: Vec<DVec3> = lifted.into_iter().map(|p| p + DVec3::Z * z).collect();
        let com = pts.iter().sum::<DVec3>() / pts.len().max(1) as f64;
        // Model origin: p_world = tilt * (flat_p - com0) + com0 + at + z.
        let t = com0 - tilt * com0 + at.extend(z);
        Rest {
            pts,
            tilt,
            t,
            com,
            on_floor,
        }
    }

    /// Where a part at rest is off balance: `None` when it lies on the floor or its
    /// centre of mass is within the box of the points that touch what holds it (within
    /// [`CONTACT_MM`]); else the unit direction from those points' centre to the centre
    /// of mass, the way it tips off.
    fn overhang(&self, r: &Rest) -> Option<DVec2> {
        if r.on_floor {
            return None;
        }
        let (mut lo, mut hi, mut sum, mut n) = (
            DVec2::splat(f64::INFINITY),
            DVec2::splat(f64::NEG_INFINITY),
            DVec2::ZERO,
            0usize,
        );
        for p in &r.pts {
            let q = p.truncate();
            let Some(c) = self.cell(q) else { continue };
            if p.z - self.h[c] <= CONTACT_MM {
                (lo, hi, sum, n) = (lo.min(q), hi.max(q), sum + q, n + 1);
            }
        }
        let com = r.com.truncate();
        let centre = sum / n.max(1) as f64;
        let held = com.cmpge(lo).all() && com.cmple(hi).all();
        (n > 0 && !held).then(|| (com - centre).normalize_or(DVec2::X))
    }

    fn cell(&self, p: DVec2) -> Option<usize> {
        let (x, y) = (
            ((p.x + TRAY_HALF_MM) / CELL_MM).floor(),
            ((p.y + TRAY_HALF_MM) / CELL_MM).floor(),
        );
        (x >= 0.0 && y >= 0.0 && (x as usize) < self.n && (y as usize) < self.n)
            .then(|| y as usize * self.n + x as usize)
    }
}

/// A pile: 1-3 kinds of part, 8-14 instances, dropped one by one anywhere over the tray
/// floor onto the current height map. Each lies on one of its stable faces, turned at
/// random about the vertical and tilted to the plane of what lies under it (up to
/// [`PILE_TILT_DEG`]); it comes to rest where its lowest point first touches (leaning,
/// not settled by physics). It then slides: off what holds it while its centre of mass
/// is not over the points it rests on, and downhill while its centre of mass would drop
/// a few centimetres away ([`SLIDES`]) by more than the angle of repose ([`REPOSE_DEG`])
/// holds. The parts spread into a heap (before session 16 they were dropped near the
/// centre of a smaller tray and did not slide or tilt to their support, and 11 parts of
/// 100 mm balanced into a column that reached 70 mm from the camera). The tray's four
/// walls are distractors.
fn pile<R: Rng + ?Sized>(models: &[&Mesh], cfg: &SceneConfig, rng: &mut R) -> Scene {
    let kinds = rng.random_range(1..=3usize).min(models.len().max(1));
    let mut chosen: Vec<usize> = (0..models.len()).collect();
    for i in (1..chosen.len()).rev() {
        chosen.swap(i, rng.random_range(0..=i));
    }
    chosen.truncate(kinds);
    let n = rng.random_range(cfg.objects.0..=cfg.objects.1);
    let mut hm = HeightMap::new();
    let mut objects = Vec::new();
    let repose = REPOSE_DEG.to_radians().tan();
    for _ in 0..n {
        if chosen.is_empty() {
            break;
        }
        let m = chosen[rng.random_range(0..chosen.len())];
        let rests = resting_rotations(models[m]);
        let weights: Vec<f64> = rests.iter().map(|r| r.1).collect();
        let (rest, _) = rests[pick_weighted(rng, &weights)];
        let yaw = DMat3::from_rotation_z(rng.random_range(0.0..std::f64::consts::TAU));
        let flat = yaw * rest;
        let pts: Vec<DVec3> = surface_points(models[m], rng)
            .into_iter()
            .map(|p| flat * p)
            .collect();
        let (lo, hi) = pts.iter().fold(
            (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        );
        let mid = (lo + hi) * 0.5;
        let half = (hi - lo) * 0.5;
        // Every spot keeps the part inside the walls; it is dropped anywhere over the
        // floor.
        let lim = (TRAY_HALF_MM - half.x.max(half.y) - 3.0).max(0.0);
        let inside = |a: DVec2| a.x.abs() <= lim && a.y.abs() <= lim;
        let mut spot = DVec2::new(rng.random_range(-lim..=lim), rng.random_range(-lim..=lim));
        let at = |s: DVec2| s - mid.truncate();
        let mut here = hm.settle(&pts, at(spot));
        for _ in 0..MAX_SLIDES {
            let next = match hm.overhang(&here) {
                Some(dir) => Some(spot + dir * SLIDES[0])
                    .filter(|s| inside(*s))
                    .map(|s| (s, hm.settle(&pts, at(s)))),
                None => SLIDES
                    .iter()
                    .flat_map(|&d| {
                        (0..8).map(move |k| {
                            let a = k as f64 * std::f64::consts::FRAC_PI_4;
                            (d, spot + DVec2::new(a.cos(), a.sin()) * d)
                        })
                    })
                    .filter(|(_, s)| inside(*s))
                    .map(|(d, s)| {
                        let r = hm.settle(&pts, at(s));
                        // How far below the slope of repose it would come to rest.
                        let gain = here.com.z - r.com.z - d * repose;
                        (s, r, gain)
                    })
                    .max_by(|a, b| a.2.total_cmp(&b.2))
                    .filter(|(_, _, gain)| *gain > 0.0)
                    .map(|(s, r, _)| (s, r)),
            };
            match next {
                Some((s, r)) => (spot, here) = (s, r),
                None => break,
            }
        }
        for p in &here.pts {
            if let Some(c) = hm.cell(p.truncate()) {
                hm.h[c] = hm.h[c].max(p.z);
            }
        }
        objects.push(Placed {
            model: m,
            pose: Pose::new(here.tilt * flat, here.t),
            albedo: rng.random_range(0.35..0.85),
        });
    }
    finish(objects, tray(rng), rng)
}

/// The most a pile part is tilted off its stable face (degrees).
pub const PILE_TILT_DEG: f64 = 40.0;
/// A pile part slides while its centre of mass one of these distances away (mm) is
/// lower...
const SLIDES: [f64; 3] = [8.0, 20.0, 40.0];
/// ...than a slope of this angle (degrees) would hold.
pub const REPOSE_DEG: f64 = 30.0;
/// A pile part's point within this (mm) of what lies under it touches it.
const CONTACT_MM: f64 = 3.0;
/// The most steps a pile part slides.
const MAX_SLIDES: usize = 60;

/// A pile part at rest at one spot: its points in the tray, the tilt to its support,
/// its translation and centre of mass.
struct Rest {
    pts: Vec<DVec3>,
    tilt: DMat3,
    t: DVec3,
    com: DVec3,
    /// Rests on the floor alone.
    on_floor: bool,
}

/// The four walls of the tray (its floor is the table), as distractor boxes.
fn tray<R: Rng + ?Sized>(rng: &mut R) -> Vec<Distractor> {
    let (h, t) = (TRAY_WALL_MM, 6.0);
    let half = TRAY_HALF_MM + t * 0.5;
    let albedo = rng.random_range(0.3..0.8);
    let long = (2.0 * half + t) as f32;
    [
        (
            DVec3::new(half, 0.0, h * 0.5),
            Vec3::new(t as f32, long, h as f32),
        ),
        (
            DVec3::new(-half, 0.0, h * 0.5),
            Vec3::new(t as f32, long, h as f32),
        ),
        (
            DVec3::new(0.0, half, h * 0.5),
            Vec3::new(long, t as f32, h as f32),
        ),
        (
            DVec3::new(0.0, -half, h * 0.5),
            Vec3::new(long, t as f32, h as f32),
        ),
    ]
    .into_iter()
    .map(|(c, size)| Distractor {
        mesh: cuboid(size),
        pose: Pose::new(DMat3::IDENTITY, c),
        albedo,
    })
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcspose_vision::mesh::primitives::cylinder;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn min_z(m: &Mesh, p: &Pose) -> f64 {
        m.vertices
            .iter()
            .map(|v| p.transform(v.as_dvec3()).z)
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn tabletop_parts_differ_rest_on_the_table_and_some_touch() {
        let ms: Vec<Mesh> = (0..6)
            .map(|i| {
                cuboid(Vec3::new(
                    40.0 + 8.0 * i as f32,
                    30.0,
                    20.0 + 4.0 * i as f32,
                ))
            })
            .collect();
        let models: Vec<&Mesh> = ms.iter().collect();
        let mut touching = 0;
        for seed in 0..10 {
            let s = Layout::Tabletop.compose(&models, &mut ChaCha8Rng::seed_from_u64(seed));
            assert!((3..=6).contains(&s.objects.len()), "seed {seed}");
            let mut ids: Vec<usize> = s.objects.iter().map(|o| o.model).collect();
            ids.sort_unstable();
            ids.dedup();
            assert_eq!(ids.len(), s.objects.len(), "seed {seed}: a repeated part");
            for o in &s.objects {
                assert!(min_z(models[o.model], &o.pose).abs() < 1e-6);
            }
            // Touching: two parts' centres closer than their half extents' sum + 3 mm
            // along x or y in world (a loose check of the slide-until-free placement).
            for (i, a) in s.objects.iter().enumerate() {
                for b in &s.objects[i + 1..] {
                    let d = (a.pose.t - b.pose.t).truncate().length();
                    let ra = models[a.model].bounds().unwrap();
                    let rb = models[b.model].bounds().unwrap();
                    let ext = |r: (Vec3, Vec3)| ((r.1 - r.0).truncate().length() * 0.5) as f64;
                    if d < ext(ra) + ext(rb) + 3.0 {
                        touching += 1;
                    }
                }
            }
        }
        assert!(touching >= 5, "{touching} close pairs in 10 scenes");
    }

    /// The highest point of a pile's parts above the floor (mm).
    fn pile_top(models: &[&Mesh], s: &Scene) -> f64 {
        s.objects
            .iter()
            .flat_map(|o| {
                let m = models[o.model];
                m.vertices.iter().map(|v| o.pose.transform(v.as_dvec3()).z)
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn pile_of_large_parts_spreads_into_a_heap_not_a_tower() {
        // Parts of the test set's size (about 100 mm): poured without sliding, 11 of
        // them once balanced into a column 700 mm high, inside the camera's least range.
        let a = cuboid(Vec3::new(100.0, 90.0, 30.0));
        let b = cuboid(Vec3::new(100.0, 70.0, 8.0));
        let models = [&a, &b];
        for seed in 0..8 {
            let s = Layout::Pile.compose(&models, &mut ChaCha8Rng::seed_from_u64(seed));
            let top = pile_top(&models, &s);

            assert!(top < 300.0, "seed {seed}: the pile is {top:.0} mm high");
            let on_floor = s
                .objects
                .iter()
                .filter(|o| min_z(models[o.model], &o.pose) < 2.0)
                .count();
            assert!(
                on_floor < s.objects.len(),
                "seed {seed}: nothing rests on another"
            );
        }
    }

    #[test]
    fn pile_parts_stack_inside_the_tray_with_repeats() {
        let a = cuboid(Vec3::new(60.0, 30.0, 15.0));
        let b = cylinder(12.0, 70.0, 16);
        let models = [&a, &b];
        let mut stacked = 0;
        for seed in 0..5 {
            let s = Layout::Pile.compose(&models, &mut ChaCha8Rng::seed_from_u64(seed));
            assert!((8..=14).contains(&s.objects.len()));
            assert_eq!(s.distractors.len(), 4, "tray walls");
            for o in &s.objects {
                let m = models[o.model];
                let z = min_z(m, &o.pose);
                assert!(z > -0.5, "seed {seed}: below the floor {z}");
                stacked += usize::from(z > 5.0);
                for v in &m.vertices {
                    let p = o.pose.transform(v.as_dvec3());
                    assert!(p.x.abs() < TRAY_HALF_MM && p.y.abs() < TRAY_HALF_MM, "{p}");
                }
            }
        }
        assert!(stacked >= 3, "only {stacked} parts rest on others");
        let e = Layout::Empty.compose(&models, &mut ChaCha8Rng::seed_from_u64(3));
        assert!(e.objects.is_empty());
        assert_eq!("pile".parse::<Layout>().unwrap(), Layout::Pile);
        assert!("heap".parse::<Layout>().unwrap_err().contains("heap"));
    }
}
