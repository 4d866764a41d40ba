//! The ratio estimator's front mass by quadrature ([`skin_prepass::mass`]) against analytic
//! answers, and the MIS sampler's front mass against it on a real bust: each is a check of the
//! other, since they share nothing but the integrand's definition.

use glam::Vec3;
use skin_core::kernel::{kernel_mass_within, kernel_radius, KernelProfile};
use skin_core::uv::UvLayout;
use skin_fixtures::shapes;
use skin_prepass::mass::front_masses;
use skin_prepass::pass::front_mass;
use skin_prepass::sampler::FrontSampler;
use skin_prepass::{run_points, shading_points, FrontNorm, PointsKind, PrepassParams};

/// On a plane the mass is the kernel's planar mass inside r_max, per channel. The plane's
/// triangles are 2.5 units wide, 7.5 mean free paths of the fastest channel: the case where a
/// rule's few values could miss the kernel's peak (for vertex points P is a corner; for texel
/// points P lies inside a triangle). Held to 1e-3 relative, ten times the rule's tolerance
/// budget (`TOLERANCE` 1e-3 of `R(0)` per unit area, measured errors ~1e-4).
#[test]
fn front_mass_on_a_plane_is_the_planar_kernel_mass() {
    let s = Vec3::new(1.0, 2.0, 3.0);
    let kernel = KernelProfile::new(s);
    let r_max = kernel_radius(s);
    let mesh = shapes::plane(30.0, 24);
    let layout = UvLayout::analyse(&mesh, 256);
    let want = Vec3::from_array(std::array::from_fn(|c| {
        kernel_mass_within(r_max, s[c]) as f32
    }));
    for kind in [PointsKind::Vertices, PointsKind::Texels(64)] {
        let points: Vec<_> = shading_points(&mesh, &layout, kind)
            .into_iter()
            .filter(|p| p.p.x.abs() <= 8.0 && p.p.y.abs() <= 8.0)
            .collect();
        assert!(points.len() >= 25, "{kind:?}: {}", points.len());
        for (p, m) in points
            .iter()
            .zip(front_masses(&mesh, &layout, &points, &kernel))
        {
            let m = m.expect("resolved");
            let rel = ((m - want) / want).abs().max_element();
            assert!(rel < 1e-3, "{kind:?} at {}: {m} against {want}", p.p);
        }
    }
}

/// On a sphere the mass is the one-dimensional quadrature of the definition over the cap
/// N.Nx > 0 (`sphere_front_reference`, with Ca). The mesh is a 256 x 128 tessellation whose
/// facets lie within 8e-5 of the sphere; held to 2e-3 relative per point.
#[test]
fn front_mass_on_a_sphere_matches_the_one_dimensional_quadrature() {
    let s = Vec3::new(3.0, 6.0, 12.0);
    let kernel = KernelProfile::new(s);
    let mesh = shapes::uv_sphere(1.0, 256, 128);
    let layout = UvLayout::analyse(&mesh, 512);
    let all = shading_points(&mesh, &layout, PointsKind::Vertices);
    let points: Vec<_> = all
        .iter()
        .copied()
        .filter(|p| p.n.y.abs() < 0.9)
        .step_by(all.len() / 64)
        .collect();
    let want = Vec3::from_array(std::array::from_fn(|c| {
        shapes::sphere_front_reference(1.0, s[c] as f64, kernel.r_max as f64) as f32
    }));
    for (p, m) in points
        .iter()
        .zip(front_masses(&mesh, &layout, &points, &kernel))
    {
        let m = m.expect("resolved");
        let rel = ((m - want) / want).abs().max_element();
        assert!(rel < 2e-3, "at {}: {m} against {want}", p.p);
    }
}

/// The MIS sampler's front mass (`1/N sum R Ca / pdf` over its kept hits) is an unbiased
/// estimate of the quadrature's on the demo bust (folds, a nose, ears, a neck meeting a
/// chest), so its mean relative difference over the points is zero within its own standard
/// error: at N = 512 each point's relative noise is about 2% (measured 1.9%), 400 points make the
/// mean's standard error about 0.06%, and the bound is five of them. A sampler density that is wrong
/// anywhere on the surface (an axis's MIS weight, a channel's reach) shows as a bias far above
/// that. The per-point spread must also be the noise of N samples, not of a bias that varies
/// from point to point: its rms below 5%.
#[test]
fn mis_front_mass_is_unbiased_against_the_quadrature_on_the_bust() {
    let mesh = shapes::bust();
    let layout = UvLayout::analyse(&mesh, 512);
    let s = Vec3::new(4.0, 9.0, 17.0);
    let kernel = KernelProfile::new(s);
    let all = shading_points(&mesh, &layout, PointsKind::Vertices);
    let points: Vec<_> = all
        .iter()
        .copied()
        .step_by((all.len() / 400).max(1))
        .collect();
    let n = 512u32;
    let params = PrepassParams {
        front_probes: n,
        back_enabled: false,
        attenuation: s,
        sampler: FrontSampler::Mis,
        norm_front: FrontNorm::Off,
        quantised: false,
        seed: 3,
        ..PrepassParams::from_scene(&skin_core::scene::Scene::default())
    };
    let traced = run_points(&mesh, &layout, points.clone(), &params, &|_| {});
    let exact = front_masses(&mesh, &layout, &points, &kernel);
    let mut diffs = Vec::new();
    for (i, m) in exact.iter().enumerate() {
        let m = m.expect("resolved");
        let probed = front_mass(&mesh, &traced.points[i], traced.front_of(i), &kernel) / n as f32;
        for c in 0..3 {
            if m[c] > 0.05 {
                diffs.push(((probed[c] - m[c]) / m[c]) as f64);
            }
        }
    }
    assert!(diffs.len() > 900, "{} channel-points", diffs.len());
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    let rms = (diffs.iter().map(|d| d * d).sum::<f64>() / diffs.len() as f64).sqrt();
    let se = rms / (diffs.len() as f64).sqrt();
    assert!(
        mean.abs() < 5.0 * se,
        "mean {mean:.5}, standard error {se:.5}"
    );
    assert!(rms < 0.05, "rms {rms:.4}");
    eprintln!("MIS against quadrature: mean {mean:.5} (se {se:.5}), rms {rms:.4}");
}

/// The breadth-first, sixteen-lane quadrature (the pass's) is the depth-first rule reorganised:
/// on the bust under a skin-like kernel, with and without the area sampler's leaves, every
/// point gets the same number of triangles and subtrees, the same verdict (resolved or
/// not), the same mass to 1e-5 relative (only the order of the sum, and `exp`'s FMA contraction
/// in the AVX2 copy, differ) and the same leaves: the same sub-triangles with the same proposal
/// masses, in another order.
#[test]
fn breadth_first_quadrature_is_the_plain_rule() {
    use skin_prepass::mass::{
        front_mass_quadrature, front_mass_quadrature_plain, MassRule, MassScratch, MassStats,
        Partition,
    };
    let (mesh, layout, kernel, tracer, mm) = bust_quadrature();
    let all = shading_points(&mesh, &layout, PointsKind::Vertices);
    let (mut sa, mut sb) = (MassScratch::default(), MassScratch::default());
    let mut compared = 0;
    for sp in all.iter().step_by((all.len() / 60).max(1)) {
        for record in [false, true] {
            let (mut pa, mut pb) = (Partition::default(), Partition::default());
            let (mut ta, mut tb) = (MassStats::default(), MassStats::default());
            let a = front_mass_quadrature(
                &mm,
                &tracer,
                &kernel,
                sp.p,
                sp.n,
                MassRule::DEFAULT,
                &mut sa,
                &mut ta,
                record.then_some(&mut pa),
            );
            let b = front_mass_quadrature_plain(
                &mm,
                &tracer,
                &kernel,
                sp.p,
                sp.n,
                MassRule::DEFAULT,
                &mut sb,
                &mut tb,
                record.then_some(&mut pb),
            );
            // The same triangles and subtrees; the first level evaluates a triangle's corners
            // for each triangle, the plain rule once per vertex, so the counts of evaluations
            // differ.
            let counts = |t: &MassStats| (t.triangles, t.subtrees, t.unresolved);
            assert_eq!(counts(&ta), counts(&tb), "at {}", sp.p);
            assert!(ta.evaluations >= tb.evaluations, "at {}", sp.p);
            let (a, b) = (a.expect("resolved"), b.expect("resolved"));
            assert!(
                ((a - b) / b.max(Vec3::splat(1e-12))).abs().max_element() <= 1e-5,
                "at {}: {a} against {b}",
                sp.p
            );
            let (mut la, mut lb) = (pa.leaves.clone(), pb.leaves.clone());
            assert_eq!(la.len(), lb.len());
            let key = |l: &skin_prepass::mass::Leaf| {
                let c = (l.bary[0] + l.bary[1] + l.bary[2]) / 3.0;
                (l.tri, (c.x * 1e6) as i64, (c.y * 1e6) as i64)
            };
            la.sort_by_key(key);
            lb.sort_by_key(key);
            for (x, y) in la.iter().zip(&lb) {
                assert_eq!(key(x), key(y));
                assert!((x.g - y.g).abs().max_element() <= 1e-5 * y.g.max_element());
                // A subtree leaf's triangles and their shares: the same sweep in both.
                if x.far_len > 0 {
                    let (rx, ry) = (pa.far_run(&mm, x), pb.far_run(&mm, y));
                    assert_eq!(rx.tri, ry.tri);
                    for k in 0..rx.len() {
                        for c in 0..3 {
                            assert_eq!(rx.share(k, c), ry.share(k, c));
                        }
                    }
                }
            }
            compared += 1;
        }
    }
    assert!(compared >= 100, "{compared}");
}

/// The far-field rule ([`skin_prepass::mass::FarField`]) is as accurate as the adaptive rule
/// triangle by triangle: on the bust under a skin-like kernel, at 200 vertex points spread over
/// it, both against a reference that resolves everything (tolerance 1e-5, 7 splits, triangles
/// the domain's edge crosses split 6 deep wherever they are, no far field). The rule only
/// changes triangles at least 2 mean free paths from P, where the adaptive rule does not split
/// either, and the triangles the domain's edge crosses are cut there in both. Measured: rms
/// 3.73e-5 against the adaptive rule's 3.71e-5, worst 1.05e-4 for both. Held: the rule's rms
/// error within a fifth of the adaptive rule's and below 1e-4, its worst below 5e-4. Sweeping
/// the crossed triangles of a subtree whole instead of cutting them (a mutation) gives 3.0e-4
/// rms; leaving out the second triangle of a cut quadrilateral, 2.6e-3. It takes a real share:
/// at least a third of the triangles the ball reaches go in subtrees. Taking subtrees whatever
/// their distance (a mutation, `near` 0) fails the first check: rms 2.5e-3, worst 2.8%.
#[test]
fn far_field_rule_is_as_accurate_as_the_adaptive_rule() {
    use skin_prepass::mass::{front_mass_quadrature, MassRule, MassScratch, MassStats};
    let (mesh, layout, kernel, tracer, mm) = bust_quadrature();
    let all = shading_points(&mesh, &layout, PointsKind::Vertices);
    let off = MassRule {
        far_field: None,
        ..MassRule::DEFAULT
    };
    let reference = MassRule {
        tolerance: 1e-5,
        max_depth: 7,
        crossing_level: 0.0,
        crossing_depth: 6,
        far_field: None,
    };
    let mut s = MassScratch::default();
    let (mut on, mut adaptive, mut tight) = (
        MassStats::default(),
        MassStats::default(),
        MassStats::default(),
    );
    let (mut se_on, mut se_off, mut worst_on, mut worst_off, mut n) = (0.0, 0.0, 0.0f32, 0.0f32, 0);
    for sp in all.iter().step_by((all.len() / 200).max(1)) {
        let mut mass = |rule, t: &mut MassStats| {
            front_mass_quadrature(&mm, &tracer, &kernel, sp.p, sp.n, rule, &mut s, t, None)
        };
        let (Some(a), Some(b), Some(r)) = (
            mass(MassRule::DEFAULT, &mut on),
            mass(off, &mut adaptive),
            mass(reference, &mut tight),
        ) else {
            continue;
        };
        let err = |m: Vec3| ((m - r) / r.max(Vec3::splat(1e-12))).abs().max_element();
        let (ea, eb) = (err(a), err(b));
        (se_on, se_off) = (se_on + (ea * ea) as f64, se_off + (eb * eb) as f64);
        (worst_on, worst_off) = (worst_on.max(ea), worst_off.max(eb));
        n += 1;
    }
    let (rms_on, rms_off) = ((se_on / n as f64).sqrt(), (se_off / n as f64).sqrt());
    println!(
        "far field on the bust, {n} points against the reference: rms {rms_on:.2e} (adaptive \
         rule {rms_off:.2e}), worst {worst_on:.2e} ({worst_off:.2e}); triangles a point {} \
         (adaptive {}), subtrees {}",
        on.triangles / n,
        adaptive.triangles / n,
        on.subtrees / n
    );
    assert!(n >= 150, "{n} points resolved");
    assert!(
        rms_on <= 1.2 * rms_off && rms_on <= 1e-4,
        "rms {rms_on} against {rms_off}"
    );
    assert!(worst_on <= 5e-4, "worst {worst_on}");
    assert!(
        on.subtrees > 0 && on.triangles * 3 <= adaptive.triangles * 2,
        "the rule took {} subtrees, {} of {} triangles left",
        on.subtrees,
        on.triangles,
        adaptive.triangles
    );
}

/// A subtree leaf of the far field draws its triangles by their own proposal
/// ([`skin_prepass::mass::FarRun`]): on the bust under a skin-like kernel, at 40 points,
/// every subtree leaf lists exactly its subtree's triangles in the domain, and each triangle's
/// share of each channel's draws is `(1 - FAR_AREA_SHARE) g_c(t) / G_c + FAR_AREA_SHARE A_t / A`,
/// with `g_c(t)` the edge-midpoint rule over the triangle of the proposal evaluated here
/// independently ([`skin_prepass::mass::proposal`], to 1e-4 of the leaf's largest share: the
/// sweep's `exp` is a fast approximation); 4 096 evenly spaced uniforms through
/// `FarRun::pick` land on each triangle within 1.5 draws of its share. Drawing by area (the
/// rule before) fails the share check on the first leaf whose kernel varies over it.
#[test]
fn subtree_leaves_draw_their_triangles_by_proposal() {
    use skin_prepass::mass::{
        front_mass_quadrature, proposal, MassRule, MassScratch, MassStats, Partition,
        FAR_AREA_SHARE, SUBTREE,
    };
    let (mesh, layout, kernel, tracer, mm) = bust_quadrature();
    let slots = tracer.slot_triangles();
    let faces = skin_prepass::face_normals(&mesh);
    let all = shading_points(&mesh, &layout, PointsKind::Vertices);
    let mut scratch = MassScratch::default();
    let (mut leaves, mut varied) = (0, 0);
    let eligible = |t: u32| {
        let t = t as usize;
        t < mesh.triangles.len()
            && mesh.is_skin_triangle(t)
            && layout.tri_chart[t] != skin_core::uv::NO_CHART
            && mesh.triangle_area(t) > 0.0
    };
    for sp in all.iter().step_by((all.len() / 40).max(1)) {
        let mut part = Partition::default();
        front_mass_quadrature(
            &mm,
            &tracer,
            &kernel,
            sp.p,
            sp.n,
            MassRule::DEFAULT,
            &mut scratch,
            &mut MassStats::default(),
            Some(&mut part),
        );
        for leaf in part.leaves.iter().filter(|l| l.far_len > 0) {
            assert!(leaf.tri & SUBTREE != 0);
            let st = *mm.subtree(leaf.tri & !SUBTREE);
            let run = part.far_run(&mm, leaf);
            let mut want: Vec<u32> = slots[st.first as usize..st.end as usize]
                .iter()
                .copied()
                .filter(|&t| eligible(t))
                .collect();
            let mut got: Vec<u32> = run.tri.to_vec();
            want.sort_unstable();
            got.sort_unstable();
            assert_eq!(got, want, "at {}: the leaf's triangles", sp.p);
            // The proposal's midpoint rule over each triangle, channel by channel.
            let g: Vec<[f64; 3]> = (0..run.len())
                .map(|t| {
                    let (tri, area) = (run.tri[t], run.area[t]);
                    let [i, j, k] = mesh.triangles[tri as usize].map(|v| v as usize);
                    let (x, n) = (&mesh.positions, &mesh.normals);
                    let mut g = [0.0f64; 3];
                    for (a, b) in [(i, j), (j, k), (k, i)] {
                        let xm = (x[a] + x[b]) * 0.5;
                        let nm = ((n[a] + n[b]) * 0.5)
                            .try_normalize()
                            .unwrap_or(faces[tri as usize]);
                        let r = sp.p.distance(xm);
                        if r > kernel.r_max {
                            continue;
                        }
                        let ca = skin_core::model::concave_attenuation(sp.p, sp.n, xm, nm);
                        let v = proposal(&kernel, r, ca, sp.n.dot(nm));
                        for c in 0..3 {
                            g[c] += (v[c] * area / 3.0) as f64;
                        }
                    }
                    g
                })
                .collect();
            let area: f64 = run.area.iter().map(|&a| a as f64).sum();
            let a = FAR_AREA_SHARE as f64;
            for c in 0..3 {
                let total: f64 = g.iter().map(|g| g[c]).sum();
                let shares: Vec<f64> = (0..run.len()).map(|k| run.share(k, c) as f64).collect();
                let top = shares.iter().cloned().fold(0.0, f64::max);
                let mut counts = vec![0u32; run.len()];
                let n = 4096;
                for i in 0..n {
                    counts[run.pick(c, (i as f32 + 0.5) / n as f32)] += 1;
                }
                let by_area: Vec<f64> = run.area.iter().map(|&a| a as f64 / area).collect();
                for k in 0..run.len() {
                    let expect = if total > 0.0 {
                        (1.0 - a) * g[k][c] / total + a * by_area[k]
                    } else {
                        by_area[k]
                    };
                    assert!(
                        (shares[k] - expect).abs() <= 1e-4 * top,
                        "at {}, channel {c}: triangle {} has share {} for {expect}",
                        sp.p,
                        run.tri[k],
                        shares[k]
                    );
                    assert!(
                        (counts[k] as f64 - shares[k] * n as f64).abs() <= 1.5,
                        "at {}, channel {c}: triangle {} drawn {} times for a share {}",
                        sp.p,
                        run.tri[k],
                        counts[k],
                        shares[k]
                    );
                }
                // The leaf's kernel varies over it (what drawing by area ignores).
                let spread = (0..run.len())
                    .map(|k| shares[k] / by_area[k])
                    .fold((f64::MAX, 0.0f64), |(lo, hi), r| (lo.min(r), hi.max(r)));
                varied += (spread.1 > 1.5 * spread.0) as u32;
            }
            leaves += 1;
        }
    }
    assert!(leaves >= 100, "{leaves} subtree leaves checked");
    assert!(
        varied >= 50,
        "only {varied} leaf-channels whose kernel varies by 1.5x"
    );
}

/// The demo bust under a skin-like kernel, with the tracer and triangle table the quadrature
/// runs on: the set-up the quadrature tests on a real mesh share.
fn bust_quadrature() -> (
    skin_core::mesh::Mesh,
    UvLayout,
    KernelProfile,
    skin_prepass::trace::Tracer,
    skin_prepass::mass::MassMesh,
) {
    let mesh = shapes::bust();
    let layout = UvLayout::analyse(&mesh, 512);
    let kernel = KernelProfile::new(Vec3::new(4.0, 9.0, 17.0));
    let tracer = skin_prepass::trace::Tracer::new(&mesh);
    let mm = skin_prepass::mass::MassMesh::new(
        &mesh,
        &layout,
        &skin_prepass::face_normals(&mesh),
        &tracer,
    );
    (mesh, layout, kernel, tracer, mm)
}

/// Every SIMD copy of the quadrature's lanes the CPU has (`skin_core::fastmath::SimdLevel`: the
/// baseline, AVX2, AVX-512) writes the same cache, byte for byte: the whole pre-pass on the
/// bust at K = 32, M = 8, with the masses by quadrature and the area sampler drawing from its
/// partition (so the leaves' proposal masses, their order and the far-field sweep's per-triangle
/// shares all enter the bytes). The lanes are as wide in every copy, so only the instructions
/// differ. On a CPU with one copy it compares that copy with itself. The AVX2 copy's far-field
/// sums scaled by 1 + f32::EPSILON (a mutation) fail it.
#[test]
fn every_simd_copy_computes_the_same_quadrature() {
    use skin_core::fastmath::{set_simd_limit, simd_level, SimdLevel};
    let mesh = shapes::bust();
    let layout = UvLayout::analyse(&mesh, 512);
    let p = PrepassParams {
        front_probes: 32,
        back_rays: 8,
        ..PrepassParams::from_scene(&skin_core::scene::Scene {
            mm_per_unit: Some(90.0),
            ..Default::default()
        })
    };
    assert_eq!(
        (p.norm_front, p.sampler),
        (FrontNorm::Quadrature, FrontSampler::Area)
    );
    let cache = || {
        let r = skin_prepass::run(&mesh, &layout, &p, &|_| {});
        assert!(r.counters.mass_subtrees > 0, "the far field must be swept");
        skin_prepass::cache_contents(&mesh, &layout, &r, &p)
            .encode()
            .expect("encode")
    };
    let widest = simd_level();
    let want = cache();
    let mut levels = Vec::new();
    for level in [SimdLevel::Baseline, SimdLevel::Avx2, SimdLevel::Avx512] {
        if level > widest {
            continue;
        }
        set_simd_limit(level);
        assert_eq!(simd_level(), level);
        let got = cache();
        set_simd_limit(SimdLevel::Avx512);
        assert!(
            got == want,
            "the {level:?} copy's cache differs from {widest:?}'s"
        );
        levels.push(level);
    }
    println!("compared the copies {levels:?}");
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        assert!(levels.len() >= 2, "{levels:?}");
    }
}

/// Points at the same place with the same normal (the sphere's pole: 32 copies of one vertex,
/// each with its own uv, as along a uv seam) share one quadrature in the pass
/// (`Counters::mass_shared`) and the seed of the first of them, and each gets exactly what the
/// pass would give it alone with that seed: its front samples (triangle, barycentrics,
/// density) and its ratio-estimator factor, recomputed here from a quadrature of its own and a
/// fresh proposal. So every copy holds the same samples, and the surface shades the same on
/// both sides of a seam. Run over the poles' 64 points and 64 others, at K = 32 with the area
/// sampler and the mass by quadrature (the defaults).
/// The pass copies a copy's samples from the point before it rather than drawing them again.
/// Three mutations fail it: the shared point's mass taken as unresolved (the proposal shared
/// without it), every other point sharing the quadrature of the point before it wherever it
/// lies, and the copy one sample short.
#[test]
fn coincident_points_share_a_quadrature_and_keep_their_own_samples() {
    use skin_prepass::mass::{front_mass_quadrature, MassMesh, MassRule, MassScratch, MassStats};
    use skin_prepass::sampler::{
        front_samples, point_seed, AreaProposal, Counters, ShadingBasis, Surface,
    };
    use skin_prepass::trace::{HitList, Tracer};
    let mesh = shapes::uv_sphere(1.0, 32, 16);
    let layout = UvLayout::analyse(&mesh, 512);
    let all = shading_points(&mesh, &layout, PointsKind::Vertices);
    let pole = |sp: &skin_prepass::ShadingPoint| sp.p.x == 0.0 && sp.p.z == 0.0;
    let mut pts: Vec<_> = all.iter().copied().filter(pole).collect();
    assert_eq!(pts.len(), 64, "the sphere's two poles, 32 copies each");
    pts.extend(
        all.iter()
            .copied()
            .filter(|sp| !pole(sp))
            .step_by(7)
            .take(64),
    );
    let mut p = PrepassParams::from_scene(&skin_core::scene::Scene::default());
    p.attenuation = Vec3::new(3.0, 6.0, 12.0);
    p.front_probes = 32;
    p.back_enabled = false;
    assert!(p.sampler == FrontSampler::Area && p.norm_front == FrontNorm::Quadrature);
    let r = run_points(&mesh, &layout, pts.clone(), &p, &|_| {});
    // A group of 32 may straddle one of the pass's chunks (64 points): then its two parts run
    // the quadrature once each.
    assert!(
        r.counters.mass_shared >= 2 * 30,
        "{} points shared a quadrature",
        r.counters.mass_shared
    );
    let kernel = p.kernel();
    let tracer = Tracer::new(&mesh);
    let normals = skin_prepass::face_normals(&mesh);
    let mm = MassMesh::new(&mesh, &layout, &normals, &tracer);
    let surf = Surface {
        mesh: &mesh,
        layout: &layout,
        tracer: &tracer,
        face_normals: &normals,
        mass: Some(&mm),
    };
    let k = p.front_probes;
    // The first copy of each pole, by index: the seed of all its copies.
    let first = |sp: &skin_prepass::ShadingPoint| {
        pts.iter()
            .position(|q| q.p == sp.p && q.n == sp.n)
            .expect("itself") as u32
    };
    for (i, sp) in pts.iter().enumerate().filter(|(_, sp)| pole(sp)) {
        let mut proposal = AreaProposal::default();
        let m = front_mass_quadrature(
            &mm,
            &tracer,
            &kernel,
            sp.p,
            sp.n,
            MassRule::DEFAULT,
            &mut MassScratch::default(),
            &mut MassStats::default(),
            Some(&mut proposal.partition),
        )
        .expect("the pole's mass resolves");
        proposal.build(&kernel);
        let mut hits = Vec::new();
        let mut kept = Vec3::ZERO;
        front_samples(
            &surf,
            &ShadingBasis::new(sp.p, sp.n, sp.dpdu),
            &kernel,
            p.sampler,
            &mut proposal,
            0..k,
            point_seed(p.seed, first(sp)),
            &mut HitList::default(),
            &mut hits,
            &mut Counters::default(),
            Some(&mut kept),
        );
        let got = r.front_of(i);
        assert_eq!(got.len(), hits.len(), "point {i}");
        let lead = r.front_of(first(sp) as usize);
        assert!(
            got.iter()
                .zip(lead)
                .all(|(a, b)| a.tri == b.tri && a.bary == b.bary),
            "point {i}: its samples are not its place's first point's"
        );
        for (a, b) in got.iter().zip(&hits) {
            assert!(
                a.tri == b.tri && a.bary == b.bary && a.pdf_area.to_bits() == b.pdf_area.to_bits(),
                "point {i}: {a:?} against {b:?}"
            );
        }
        assert_eq!(kept, front_mass(&mesh, sp, got, &kernel), "point {i}");
        let (mn, mk) = (m / 1.0, kept / k as f32);
        let want = Vec3::select(mk.cmpgt(Vec3::ZERO), mn / mk, Vec3::ONE);
        assert_eq!(
            Vec3::from(r.norm[i].front).to_array().map(f32::to_bits),
            want.to_array().map(f32::to_bits),
            "point {i}: factor {:?} against {want}",
            r.norm[i].front
        );
    }
}
