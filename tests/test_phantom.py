"""Tests of the ground-truth phantom (thesis section 6.1.1)."""

import json

import cv2
import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from toolkit.phantom import Phantom, Placement, load_phantom, make_phantom, phantom_names, phantom_spec

DOT_AREA = np.pi * 3.175**2


@pytest.fixture(scope="module")
def default():
    return load_phantom("default")


@pytest.fixture(scope="module")
def randoms():
    return [make_phantom(seed) for seed in range(6)]


# ------------------------------------------------------------------ cavity surface


def test_floor_and_rim(default):
    g = np.linspace(-16, 16, 641)
    gx, gy = np.meshgrid(g, g)
    z = default.height(gx, gy)
    assert z.min() == pytest.approx(-7.0, abs=0.3)
    assert default.height(0.0, 0.0) == pytest.approx(-7.0, abs=0.3)
    deepest = np.unravel_index(np.argmin(z), z.shape)
    assert np.hypot(gx[deepest], gy[deepest]) < 3.0  # the floor is at the centre
    assert z.max() <= 0.0
    assert default.rim_radius_mm == pytest.approx(np.sqrt(20**2 - 13**2))
    t = np.linspace(0, 2 * np.pi, 100)
    rim = default.rim_radius_mm
    np.testing.assert_allclose(default.height(0.999 * rim * np.cos(t), 0.999 * rim * np.sin(t)), 0.0, atol=0.05)
    assert np.all(default.height(20 * np.cos(t), 20 * np.sin(t)) == 0.0)


def test_height_follows_spherical_cap_within_roughness(default):
    r = np.linspace(0, 11, 50)
    cap = (20.0 - 7.0) - np.sqrt(20.0**2 - r**2)
    z = default.height(r, np.zeros_like(r))
    assert np.abs(z - cap).max() < 0.3  # sub-millimetre bumps
    assert np.abs(z - cap).std() > 0.005  # but the wall is rough, not a perfect sphere


def test_height_broadcasts_and_validates(default):
    assert default.height(np.zeros((3, 4)), 0.0).shape == (3, 4)
    assert default.normal(np.zeros(5), np.zeros(5)).shape == (5, 3)
    with pytest.raises(ValueError, match="x and y must be finite"):
        default.height(np.nan, 0.0)
    with pytest.raises(ValueError, match="x and y must broadcast together"):
        default.height(np.zeros(3), np.zeros(4))


def test_normal_matches_finite_differences(default):
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-10, 10, 200), rng.uniform(-10, 10, 200)
    h = 1e-5
    gx = (default.height(x + h, y) - default.height(x - h, y)) / (2 * h)
    gy = (default.height(x, y + h) - default.height(x, y - h)) / (2 * h)
    expect = np.column_stack([-gx, -gy, np.ones_like(gx)])
    expect /= np.linalg.norm(expect, axis=1, keepdims=True)
    n = default.normal(x, y)
    np.testing.assert_allclose(n, expect, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.all(n[:, 2] > 0)  # up, out of the tissue


def test_sample_surface_on_wall_and_uniform_by_area(default):
    pts = default.sample_surface(20000, seed=1)
    assert pts.shape == (20000, 3)
    np.testing.assert_allclose(pts[:, 2], default.height(pts[:, 0], pts[:, 1]))
    assert np.all(np.hypot(pts[:, 0], pts[:, 1]) < default.rim_radius_mm)
    # the area of a spherical zone is 2 pi R h: the share of points below z = -3.5 is the share of area
    R, zc = 20.0, 13.0
    area = lambda z_top: 2 * np.pi * R * (z_top - (zc - R))  # noqa: E731  zone from the floor to z_top
    expected = area(-3.5) / area(0.0)
    assert np.mean(pts[:, 2] < -3.5) == pytest.approx(expected, abs=0.015)
    np.testing.assert_array_equal(default.sample_surface(50, seed=3), default.sample_surface(50, seed=3))


# ------------------------------------------------------------------ residues


def test_default_has_the_thesis_dot_and_a_tendril_residue(default):
    labels = [r.label for r in default.residues]
    assert labels == ["dot", "tendril_blob"]
    dot = default.residues[0]
    assert dot.area_mm2 == pytest.approx(DOT_AREA, rel=0.02)
    assert dot.equivalent_diameter_mm == pytest.approx(6.35, rel=0.02)
    assert dot.circularity > 0.99
    tendril = default.residues[1]
    assert tendril.circularity < 0.5
    # its tendrils are narrower than the 3 mm tool: opening by the tool radius removes them
    poly = Polygon(tendril.outline_2d)
    opened = poly.buffer(-1.5).buffer(1.5)
    assert poly.difference(opened).area > 2.0


def _all_residues(phantoms):
    return [(p, r) for p in phantoms for r in p.residues]


def test_contours_lie_on_the_surface_inside_the_rim(default, randoms):
    for p, r in _all_residues([default, *randoms]):
        err = np.abs(r.contour[:, 2] - p.height(r.contour[:, 0], r.contour[:, 1]))
        assert err.max() < 0.05, (p.name, r.id)
        assert np.all(np.hypot(r.contour[:, 0], r.contour[:, 1]) < p.rim_radius_mm), (p.name, r.id)
        ierr = np.abs(r.interior[:, 2] - p.height(r.interior[:, 0], r.interior[:, 1]))
        assert ierr.max() < 0.05


def test_interior_points_fill_the_outline(default, randoms):
    for p, r in _all_residues([default, *randoms]):
        poly = Polygon(r.polygon)
        assert poly.is_valid
        inside = shapely.contains_xy(poly.buffer(1e-6), r.interior[:, 0], r.interior[:, 1])
        assert inside.all(), (p.name, r.id)
        # 0.2 mm grid on the guidance plane: about area / 0.04 points
        assert len(r.interior) == pytest.approx(r.area_mm2 / 0.04, rel=0.1)


def test_polygon_is_xy_outline_of_contour(default):
    for r in default.residues:
        np.testing.assert_allclose(Polygon(r.polygon).area, Polygon(r.contour[:, :2]).area)
        assert Polygon(r.polygon).exterior.is_ccw


def test_residues_are_painted_green_where_their_outline_is(default):
    for r in default.residues:
        inner = Polygon(r.polygon).buffer(-0.2)
        cx, cy = inner.representative_point().coords[0]
        assert default.label_at(cx, cy) == r.id
        rgb = default.sample_texture(cx, cy)
        assert rgb[1] > rgb[0] + 60 and rgb[1] > rgb[2] + 60  # green
    assert default.label_at(12.0, -9.0) == 0
    # painted area equals the XY outline's area to within a pixel ring
    px_area = 1.0 / default.px_per_mm**2
    for r in default.residues:
        painted = np.count_nonzero(default.labels == r.id) * px_area
        poly = Polygon(r.polygon)
        assert painted == pytest.approx(poly.area, abs=poly.length / default.px_per_mm)


def test_residues_do_not_overlap(randoms):
    for p in randoms:
        polys = [Polygon(r.polygon) for r in p.residues]
        for i in range(len(polys)):
            for j in range(i + 1, len(polys)):
                assert polys[i].distance(polys[j]) > 1.0, p.name


def test_random_phantoms_have_one_to_three_residues(randoms):
    counts = [len(p.residues) for p in randoms]
    assert all(1 <= c <= 3 for c in counts)
    assert len({tuple(r.label for r in p.residues) for p in randoms}) > 1  # they differ


# ------------------------------------------------------------------ texture


def test_texture_layout(default):
    n = int(round(36 * 40))
    assert default.texture.shape == (n, n, 3) and default.texture.dtype == np.uint8
    assert default.labels.shape == (n, n)
    assert not default.texture.flags.writeable
    # tissue is pink-grey: red channel dominates on average outside the residues
    tissue = default.texture[default.labels == 0].reshape(-1, 3).mean(axis=0)
    assert tissue[0] > tissue[1] + 15 and tissue[0] > tissue[2] + 15


def test_texture_has_features_everywhere_for_orb(default):
    """Neighbouring SFE views (about 14 mm wide at 12 mm) must find corners to match anywhere."""
    grey = cv2.cvtColor(np.ascontiguousarray(default.texture), cv2.COLOR_RGB2GRAY)
    orb = cv2.ORB_create(nfeatures=5000)
    ppm = default.px_per_mm

    def count(win_mm, step_mm, max_tumor):
        win, step = int(win_mm * ppm), int(step_mm * ppm)
        out = []
        for r0 in range(80, grey.shape[0] - win - 80 + 1, step):
            for c0 in range(80, grey.shape[1] - win - 80 + 1, step):
                if np.mean(default.labels[r0:r0 + win, c0:c0 + win] > 0) <= max_tumor:
                    out.append(len(orb.detect(grey[r0:r0 + win, c0:c0 + win], None)))
        return out

    tissue = count(8, 8, 0.1)  # healthy 8 mm patches: vessels and sulci everywhere
    assert len(tissue) >= 10 and min(tissue) >= 300, tissue
    views = count(14, 4, 1.0)  # every SFE-sized footprint on the 4 mm scan grid, residues included
    assert min(views) >= 800, views


def test_uv_mapping(default):
    np.testing.assert_allclose(default.uv_from_xy(-18.0, -18.0), [0.0, 0.0])
    np.testing.assert_allclose(default.uv_from_xy(18.0, 18.0), [1.0, 1.0])
    # texture row 0 is the largest y: the top-left pixel's colour is what sample_texture finds there
    x, y = -18.0 + 0.5 / 40, 18.0 - 0.5 / 40
    np.testing.assert_allclose(default.sample_texture(x, y), default.texture[0, 0])


# ------------------------------------------------------------------ determinism and I/O


def test_same_seed_same_phantom():
    a, b = make_phantom(11), make_phantom(11)
    assert a.spec == b.spec
    np.testing.assert_array_equal(a.texture, b.texture)
    np.testing.assert_array_equal(a.labels, b.labels)
    for ra, rb in zip(a.residues, b.residues):
        np.testing.assert_array_equal(ra.contour, rb.contour)
        np.testing.assert_array_equal(ra.interior, rb.interior)
    g = np.linspace(-15, 15, 31)
    np.testing.assert_array_equal(a.height(*np.meshgrid(g, g)), b.height(*np.meshgrid(g, g)))
    c = make_phantom(12)
    assert not np.array_equal(a.texture, c.texture)


def test_json_round_trip(tmp_path, default):
    path = default.to_json(tmp_path / "copy.json")
    again = load_phantom(path)
    np.testing.assert_array_equal(again.texture, default.texture)
    assert json.loads(path.read_text())["residues"] == default.spec["residues"]


def test_obj_export(tmp_path, default):
    obj = default.to_obj(tmp_path, spacing_mm=0.5)
    assert obj.exists() and (tmp_path / "default.mtl").exists() and (tmp_path / "default_texture.png").exists()
    vertices, faces, uvs = default.mesh(spacing_mm=0.5)
    text = obj.read_text().splitlines()
    assert sum(line.startswith("v ") for line in text) == len(vertices)
    assert sum(line.startswith("vt ") for line in text) == len(uvs)
    assert sum(line.startswith("f ") for line in text) == len(faces)
    # faces point up (counter-clockwise seen from above)
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    assert np.all(np.cross(b - a, c - a)[:, 2] > 0)
    png = cv2.imread(str(tmp_path / "default_texture.png"))[..., ::-1]
    np.testing.assert_array_equal(png, default.texture)
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(obj), enable_post_processing=False)
    assert len(mesh.triangles) == len(faces)
    assert np.asarray(mesh.vertices)[:, 2].min() == pytest.approx(vertices[:, 2].min(), abs=1e-4)


def test_load_phantom_errors():
    assert "default" in phantom_names()
    with pytest.raises(ValueError, match=r"name must be one of \[.*'default'.*\]"):
        load_phantom("no-such-phantom")
    with pytest.raises(TypeError, match="name must be a str or Path"):
        load_phantom(3)


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"seed": 1, "n_residues": 0}, ValueError, "n_residues must be 1, 2 or 3, got 0"),
        ({"seed": 1, "n_residues": 4}, ValueError, "n_residues must be 1, 2 or 3, got 4"),
        ({"seed": 1, "shapes": ["hexagon"]}, ValueError, "shapes must be drawn from"),
        ({"seed": 1.5}, TypeError, "seed must be an int"),
        ({"seed": 1, "depth_mm": 25.0}, ValueError, "depth_mm must be < curvature_radius_mm"),
    ],
)
def test_make_phantom_validates(kwargs, error, message):
    with pytest.raises(error, match=message):
        make_phantom(**kwargs)


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"reach": 1.2}, ValueError, r"reach must be in \(0, 1\]"),
        ({"gap_mm": 0.0}, ValueError, "gap_mm must be > 0"),
        ({"rule": "anywhere"}, ValueError, "rule must be 'fit' or 'draw'"),
        ({"hard_case": "wet"}, ValueError, "hard_case must be one of"),
        ({"rim_reach": (0.95, 0.9)}, ValueError, "rim_reach must be two shares"),
        ({"rim_reach": (0.9, 0.92, 0.95)}, ValueError, r"rim_reach must be two shares \(lo, hi\)"),
        ({"bland_chance": 2.0}, ValueError, r"bland_chance must be in \[0, 1\]"),
    ],
)
def test_placement_validates(kwargs, error, message):
    with pytest.raises(error, match=message):
        Placement(**kwargs)
    with pytest.raises(TypeError, match="placement must be a Placement"):
        make_phantom(1, placement={"reach": 0.5})


def _gaps(spec):
    """The outlines of a definition's residues in XY, and their smallest distance apart."""
    import shapely.affinity
    from shapely.geometry import Polygon

    from toolkit.shapes import make_shape

    polys = [shapely.affinity.translate(shapely.affinity.rotate(Polygon(make_shape(r["shape"], **r["params"])),
                                                                r["angle_rad"], origin=(0, 0), use_radians=True),
                                        *r["center_mm"]) for r in spec["residues"]]
    return polys, min((a.distance(b) for i, a in enumerate(polys) for b in polys[i + 1:]), default=np.inf)


def test_placements_keep_their_rules():
    rim = np.sqrt(20.0**2 - 13.0**2)
    for seed in range(12):
        polys, gap = _gaps(phantom_spec(seed))  # the default: wholly within 72 % of the rim, 3 mm apart
        assert gap >= 3.0 - 0.02 and max(np.hypot(*np.asarray(p.exterior.coords).T).max() for p in polys) <= 0.72 * rim
        rim_case = phantom_spec(seed, placement=Placement(hard_case="near the rim"))
        far = np.hypot(*np.asarray(_gaps(rim_case)[0][0].exterior.coords).T).max()
        assert 0.90 * rim <= far <= 0.95 * rim
        polys, gap = _gaps(phantom_spec(seed, placement=Placement(hard_case="two close", rule="draw", gap_mm=1.5)))
        assert len(polys) >= 2 and 1.0 - 0.06 <= polys[0].distance(polys[1]) <= 2.0 + 0.11
        sparse = phantom_spec(seed, placement=Placement(hard_case="feature-sparse"))
        (patch,) = sparse["texture"]["bland_regions"]  # over one of its residues
        assert patch["center_mm"] in [r["center_mm"] for r in sparse["residues"]]
    assert "bland_regions" not in phantom_spec(0)["texture"]


def test_the_trials_phantoms_are_make_phantoms_with_their_placement():
    from toolkit.trials import TrialSpec
    from toolkit.trials.spec import placement

    for seed in (0, 3, 7, 19):
        spec = TrialSpec.from_seed(seed)
        drawn = phantom_spec(seed, placement=placement(spec.hard_case), name=f"trial-{seed}",
                             description=spec.phantom["description"])
        assert drawn == spec.phantom
        polys, gap = _gaps(drawn)
        assert gap >= 0.5 - 0.06  # small next to big comes as near as 0.5 mm; the rest 1.5 mm apart
        assert max(np.hypot(*np.asarray(p.exterior.coords).T).max() for p in polys) <= 0.95 * np.sqrt(20.0**2 - 13.0**2)


def test_spec_validation():
    base = {"residues": [{"shape": "dot", "center_mm": [0, 0]}]}
    assert len(Phantom(base).residues) == 1
    with pytest.raises(ValueError, match="residues must be a list of 1 to 3 residues"):
        Phantom({"residues": []})
    with pytest.raises(ValueError, match=r"residues\[0\].shape must be one of"):
        Phantom({"residues": [{"shape": "cube", "center_mm": [0, 0]}]})
    with pytest.raises(ValueError, match="reaches the rim"):
        Phantom({"residues": [{"shape": "dot", "center_mm": [14.0, 0.0]}]})
    with pytest.raises(ValueError, match=r"cavity.roughness_mm must be in \[0, 0.5\)"):
        Phantom({**base, "cavity": {"roughness_mm": 2.0}})


def test_surface_distance_and_rigid_alignment_against_the_wall():
    from scipy.spatial.transform import Rotation

    p = load_phantom()
    floor = np.array([[0.0, 0.0, float(p.height(0.0, 0.0)) + 0.1]])
    assert p.surface_distance(floor)[0] == pytest.approx(0.1, abs=1e-3)  # near-flat floor: about the height
    pts = p.sample_surface(4000, seed=3)
    R = Rotation.from_rotvec([0.01, -0.02, 0.015]).as_matrix()
    moved = pts @ R.T + [0.4, -0.3, 0.6]
    assert np.sqrt(np.mean(p.surface_distance(moved) ** 2)) > 0.3
    from toolkit.evaluation import align_to_surface

    R_fit, t_fit, d = align_to_surface(moved, p)
    assert np.sqrt(np.mean(d**2)) < 1e-3  # the shape is exact once the motion is undone
    # the motion found is the one applied, undone
    assert np.allclose(R_fit @ R, np.eye(3), atol=1e-3) and np.allclose(R_fit @ [0.4, -0.3, 0.6] + t_fit, 0, atol=0.02)
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\)"):
        p.surface_distance(np.zeros((4, 2)))


def test_the_outcome_measures_how_far_the_planned_via_points_lie_below_the_true_wall():
    from types import SimpleNamespace

    from toolkit.evaluation import procedure_outcome
    from toolkit.sim.tissue import Outcome

    phantom = load_phantom()
    xy = np.array([[0.0, 0.0], [2.0, 1.0], [-3.0, 2.0]])
    wall = phantom.height(xy[:, 0], xy[:, 1])
    plan = SimpleNamespace(segments=[np.column_stack([xy[:2], wall[:2] + [0.1, -0.3]]),
                                     np.column_stack([xy[2:], wall[2:] + 0.2])])
    ids = [r.id for r in phantom.residues]
    tissue = Outcome({i: 0.0 for i in ids}, {i: 1.0 for i in ids}, 0.0)
    # the executor's log: each via-point (segment, index) and when it was reached
    log = SimpleNamespace(via_points=[SimpleNamespace(segment=0, index=0, time=10.0),
                                      SimpleNamespace(segment=0, index=1, time=20.0),
                                      SimpleNamespace(segment=1, index=0, time=30.0)])
    approved = {"choice": {1: SimpleNamespace(action="approve", plan=plan)}, "execution": {1: log},
                "residues": [], "check": {}}
    skipped = {"choice": {1: SimpleNamespace(action="skip", plan=None)}, "residues": [], "check": {}}
    # the deepest via-point is 0.3 mm below the wall; a skipped residue's plan does not count
    assert procedure_outcome(phantom, tissue, [approved, skipped]).via_below_wall_mm == pytest.approx(0.3)
    assert np.isnan(procedure_outcome(phantom, tissue, [skipped]).via_below_wall_mm)
    # a via-point the executor never reached does not count either
    unreached = {**approved, "execution": {1: SimpleNamespace(via_points=log.via_points[:1] + log.via_points[2:])}}
    assert procedure_outcome(phantom, tissue, [unreached]).via_below_wall_mm == pytest.approx(-0.1)
    # a tissue that drifted: each via-point against the wall where it was at that via-point's time
    drift = lambda t: np.array([0.1 * t, 0.0, 0.0])  # noqa: E731  1 mm at 10 s, 2 at 20, 3 at 30
    moved = xy - np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    expected = np.max(phantom.height(moved[:, 0], moved[:, 1]) - np.r_[wall[:2] + [0.1, -0.3], wall[2:] + 0.2])
    got = procedure_outcome(phantom, tissue, [approved], tissue_offset=drift).via_below_wall_mm
    assert got == pytest.approx(expected) and abs(got - 0.3) > 0.05
