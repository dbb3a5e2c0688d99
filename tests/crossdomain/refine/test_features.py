import numpy as np
import pytest

from crossdomain.core import PointCloud
from crossdomain.core.errors import ValidationError
from crossdomain.refine import SCALAR_FEATURES, compute_features, eigenvalue_features, knn_graph, radius_graph
from crossdomain.refine._pca import eig3
from crossdomain.testing.features import point_features


def test_horizontal_plane(shapes):
    xyz = shapes.grid_plane(15, 15, jitter=0.02) + np.array([4.5e5, 5.4e6, 250.0])
    f = compute_features(xyz, k=16)
    assert f["valid"].all()
    np.testing.assert_allclose(f["verticality"], 0.0, atol=1e-3)
    np.testing.assert_allclose(f["normals"], np.tile([0, 0, 1], (len(xyz), 1)), atol=1e-6)
    np.testing.assert_allclose(f["surface_variation"], 0.0, atol=1e-9)
    np.testing.assert_allclose(f["sphericity"], 0.0, atol=1e-9)
    # a square neighbourhood of a regular grid has l1 ~ l2: planarity near 1, paper curvature near 0.5
    inner = (np.abs(xyz[:, 0] - xyz[:, 0].mean()) < 0.4) & (np.abs(xyz[:, 1] - xyz[:, 1].mean()) < 0.4)
    assert f["planarity"][inner].min() > 0.5
    assert np.abs(f["curvature"][inner] - 0.5).max() < 0.25


def test_vertical_plane_is_90_degrees(shapes):
    xyz = shapes.grid_plane(12, 12, u=(1.0, 1.0, 0.0) / np.sqrt(2), v=(0.0, 0.0, 1.0), jitter=0.01)
    f = compute_features(xyz, k=12)
    np.testing.assert_allclose(f["verticality"], 90.0, atol=1e-3)
    np.testing.assert_allclose(np.abs(f["normals"] @ np.array([1, -1, 0]) / np.sqrt(2)), 1.0, atol=1e-6)


def test_line_has_linearity_one():
    xyz = np.c_[np.linspace(0, 3, 40), np.linspace(0, 1.5, 40), np.zeros(40)]
    f = compute_features(xyz, k=6)
    np.testing.assert_allclose(f["linearity"], 1.0, atol=1e-9)
    np.testing.assert_allclose(f["planarity"], 0.0, atol=1e-9)
    np.testing.assert_allclose(f["curvature"], 1.0, atol=1e-9)
    # l2 = l3 = 0: the normal is the unit vector normal to the line nearest to up
    np.testing.assert_allclose(f["normals"], np.tile([0, 0, 1], (40, 1)), atol=1e-6)
    vertical = compute_features(np.c_[np.zeros(20), np.zeros(20), np.arange(20.0)], k=5)
    np.testing.assert_allclose(vertical["verticality"], 90.0, atol=1e-6)


def test_sphere_normals_radial_and_oriented_to_viewpoint(shapes):
    xyz = shapes.sphere(4000, radius=2.0, center=(1.0, 2.0, 3.0))
    f = compute_features(xyz, k=10, viewpoint=(1.0, 2.0, 3.0))
    radial = (xyz - [1.0, 2.0, 3.0]) / 2.0
    cos = np.einsum("ij,ij->i", f["normals"].astype(np.float64), radial)
    assert cos.max() < -0.999  # towards the centre
    outward = compute_features(xyz, k=10, viewpoint=(xyz - [1.0, 2.0, 3.0]) * 3 + [1.0, 2.0, 3.0])
    assert np.einsum("ij,ij->i", outward["normals"].astype(np.float64), radial).min() > 0.999
    # a small cap of a sphere is nearly flat
    assert f["surface_variation"].max() < 1e-3


def test_vertical_cylinder(shapes):
    xyz = shapes.cylinder(120, 40, radius=1.0, height=2.0)
    f = compute_features(xyz, k=9)  # the 3 x 3 grid block: symmetric about each point
    inner = (xyz[:, 2] > 0.15) & (xyz[:, 2] < 1.85)
    np.testing.assert_allclose(f["verticality"][inner], 90.0, atol=1e-3)
    # one-sided neighbourhoods at the rims tilt a little: the farther kNN picks sit lower on the arc
    assert f["verticality"].min() > 88.0
    radial = xyz.copy()
    radial[:, 2] = 0
    cos = np.abs(np.einsum("ij,ij->i", f["normals"].astype(np.float64), radial))
    np.testing.assert_allclose(cos[inner], 1.0, atol=1e-6)
    # the paper's curvature of a (locally flat) cylinder patch and the surface variation
    assert f["surface_variation"][inner].max() < 2e-3


def test_matches_numpy_reference_on_random_neighbourhoods():
    rng = np.random.default_rng(7)
    xyz = np.concatenate([rng.normal(0, [1.0, 0.5, 0.05], (600, 3)), rng.random((200, 3)) + 3]) + 1e5
    g = knn_graph(xyz, k=15)
    f = compute_features(xyz, graph=g)
    idx, _ = g.as_dense()
    for i in range(0, len(xyz), 13):
        ref = point_features(xyz, idx[i])
        np.testing.assert_allclose(f["eigenvalues"][i], [ref["l1"], ref["l2"], ref["l3"]], rtol=1e-6,
                                   atol=1e-9 * ref["l1"])
        for name in SCALAR_FEATURES:
            np.testing.assert_allclose(f[name][i], ref[name], rtol=2e-5, atol=2e-5, err_msg=name)
        n_ref = np.array([ref["nx"], ref["ny"], ref["nz"]])
        assert abs(float(f["normals"][i] @ n_ref)) > 1 - 1e-6


def test_eig3_matches_eigh():
    rng = np.random.default_rng(0)
    for spectrum in ([3.0, 2.0, 1.0], [1.0, 1e-3, 1e-7], [1.0, 1.0 - 1e-9, 1e-4], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        a = q @ np.diag(spectrum) @ q.T
        a = (a + a.T) / 2
        l1, l2, l3, nx, ny, nz = eig3(a[0, 0], a[0, 1], a[0, 2], a[1, 1], a[1, 2], a[2, 2], 0.0, 0.0, 1.0)
        w, v = np.linalg.eigh(a)
        np.testing.assert_allclose([l1, l2, l3], np.maximum(w[::-1], 0), atol=1e-8 * max(spectrum[0], 1e-300))
        if spectrum[1] - spectrum[2] > 1e-6:
            assert abs(v[:, 0] @ [nx, ny, nz]) > 1 - 1e-9
        if spectrum == [0.0, 0.0, 0.0]:
            assert np.isnan([nx, ny, nz]).all()


def test_duplicated_points_are_invalid_not_dropped():
    xyz = np.concatenate([np.zeros((5, 3)), np.random.default_rng(0).random((30, 3)) + 5])
    f = compute_features(xyz, k=5)
    assert f["valid"].tolist() == [False] * 5 + [True] * 30
    for name in SCALAR_FEATURES:
        assert np.isnan(f[name][:5]).all() and np.isfinite(f[name][5:]).all()
    assert np.isnan(f["normals"][:5]).all() and f["count"].tolist() == [5] * 35


def test_small_radius_rows_are_invalid():
    xyz = np.array([[0.0, 0, 0], [0.1, 0, 0], [5, 0, 0], [5.15, 0, 0], [5.0, 0.15, 0]])
    f = compute_features(xyz, graph=radius_graph(xyz, radius_m=0.2))
    assert f["count"].tolist() == [2, 2, 3, 2, 2]
    assert f["valid"].tolist() == [False, False, True, False, False]


def test_up_direction_changes_verticality(shapes):
    xyz = shapes.grid_plane(10, 10, jitter=0.01)
    f = compute_features(PointCloud(xyz), k=9, up=(1.0, 0.0, 0.0))
    np.testing.assert_allclose(f["verticality"], 90.0, atol=1e-3)
    assert (f["normals"][:, 2] != 0).all()


def test_bad_inputs():
    xyz = np.random.default_rng(0).random((10, 3))
    with pytest.raises(ValidationError, match="k: expected at most the number of points"):
        compute_features(xyz, k=11)
    with pytest.raises(ValidationError, match="graph: built for 10 points, the cloud has 9"):
        compute_features(xyz[:9], graph=knn_graph(xyz, k=3))
    with pytest.raises(ValidationError, match="up: expected a non-zero direction"):
        compute_features(xyz, k=3, up=(0, 0, 0))
    with pytest.raises(ValidationError, match="viewpoint: expected shape \\(10, 3\\)"):
        compute_features(xyz, k=3, viewpoint=np.zeros((4, 3)))
    bad = xyz.copy()
    bad[3] = np.inf
    with pytest.raises(ValidationError, match="NaN or inf"):
        compute_features(bad, k=3)


def test_eigenvalue_features_formulas():
    f = eigenvalue_features(np.array([[4.0, 2.0, 1.0], [0.0, 0.0, 0.0]]))
    s = 7.0
    expected = {"linearity": 0.5, "planarity": 0.25, "sphericity": 0.25, "anisotropy": 0.75, "curvature": 4 / s,
                "surface_variation": 1 / s, "omnivariance": (8 / s ** 3) ** (1 / 3),
                "eigenentropy": -sum(e / s * np.log(e / s) for e in (4, 2, 1))}
    for name, value in expected.items():
        np.testing.assert_allclose(f[name][0], value, rtol=1e-6, err_msg=name)
        assert np.isnan(f[name][1])


def test_mapping_to_pgeof_names():
    pgeof = pytest.importorskip("pgeof")
    rng = np.random.default_rng(2)
    xyz = rng.normal(0, [1.0, 0.6, 0.1], (500, 3))
    g = knn_graph(xyz, k=12)
    ours = compute_features(xyz, graph=g)
    theirs = pgeof.compute_features(xyz.astype(np.float32), g.indices.astype(np.uint32), g.indptr.astype(np.uint32))
    s = np.sqrt(ours["eigenvalues"])
    # pgeof uses sqrt(eigenvalues) and a 1e-3 guard in its denominators
    np.testing.assert_allclose(theirs[:, 1], (s[:, 1] - s[:, 2]) / (s[:, 0] + 1e-3), atol=2e-4)  # Planarity
    np.testing.assert_allclose(theirs[:, 10], s[:, 2] / (s.sum(axis=1) + 1e-3), atol=2e-4)  # Curvature
    np.testing.assert_allclose(np.abs(theirs[:, 6]), np.abs(ours["normals"][:, 2]), atol=1e-4)  # Normal_z


def test_viewpoint_orientation_without_a_graph_at_survey_coordinates():
    rng = np.random.default_rng(0)
    xyz = np.c_[rng.random((3000, 2)) * 10 + [1000.0, 2000.0], 10 + rng.normal(0, 1e-3, 3000)]
    vp = np.array([1005.0, 2005.0, 5.0])  # below the plane
    for f in (compute_features(xyz, k=10, viewpoint=vp), compute_features(xyz, graph=knn_graph(xyz, k=10), viewpoint=vp)):
        assert (((vp - xyz) * f["normals"]).sum(axis=1) >= 0).all()
