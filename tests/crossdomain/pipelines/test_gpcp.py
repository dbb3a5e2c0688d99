import cv2
import numpy as np
import pytest

from crossdomain.core.camera import PinholeCamera
from crossdomain.core.classmap import ClassMap
from crossdomain.core.errors import ValidationError
from crossdomain.core.pointcloud import PointCloud
from crossdomain.core.rigid import Rigid3
from crossdomain.geometry.visibility import project_points
from crossdomain.io.images import read_image
from crossdomain.io.rgbd import RGBDFrame
from crossdomain.io.figures import orbit_view, render_labels_png
from crossdomain.pipelines.rgbd.gpcp import GPCPConfig, gpcp_label_cloud, label_frame, perturbation, render_virtual_image
from crossdomain.segmenters import CallableSegmenter
from crossdomain.synthetic.room import ROOM_CLASSES, make_room_scene


@pytest.fixture(scope="module")
def view():
    return make_room_scene().views[0]


def _hash_segmenter(classes=7):
    """A per-pixel segmenter: any colour change at a pixel changes its label."""
    cm = ClassMap(tuple(f"c{i}" for i in range(classes)))
    return CallableSegmenter(lambda im: ((im[..., 0].astype(np.int64) * 7 + im[..., 1] * 3 + im[..., 2]) % classes)
                             .astype(np.int32), class_map=cm)


def _colour_segmenter(view):
    """Nearest class colour, then a 5x5 median: a segmenter with context, hurt by holes (black = background)."""
    protos = np.array([view.frame.color[view.labels == c].mean(0) if (view.labels == c).any() else [0, 0, 0]
                       for c in range(len(ROOM_CLASSES))])

    def fn(im):
        d = ((im[:, :, None, :].astype(np.float64) - protos[None, None]) ** 2).sum(-1)
        lab = d.argmin(-1).astype(np.uint8)
        lab[im.sum(-1) == 0] = 0
        return cv2.medianBlur(lab, 5).astype(np.int32)

    return CallableSegmenter(fn, class_map=ROOM_CLASSES)


def test_identity_every_valid_pixel_gets_its_own_label(view):
    truth = CallableSegmenter(lambda im: view.labels.copy(), class_map=ROOM_CLASSES)  # the ground-truth mask
    res = label_frame(view.frame, truth)
    cloud = res.cloud
    assert len(cloud) == int((view.frame.depth > 0).sum())
    np.testing.assert_array_equal(cloud.fields["labels"], view.labels[cloud.fields["row"], cloud.fields["col"]])
    assert res.report["labelled"] == 1.0 and res.report["agreement"] == 1.0 and res.report["agreement_all"] == 1.0
    # the virtual image is the photo at every valid-depth pixel, so a per-pixel segmenter agrees too
    hashed = label_frame(view.frame, _hash_segmenter())
    np.testing.assert_array_equal(hashed.result.virtual.image, view.frame.color)
    np.testing.assert_array_equal(hashed.cloud.fields["labels"],
                                  hashed.real_labels[cloud.fields["row"], cloud.fields["col"]])


def test_identity_with_invalid_depth_keeps_holes_unlabelled():
    scene = make_room_scene()
    v = scene.views[0]
    depth = v.frame.depth.copy()
    depth[40:60, 50:90] = 0.0   # a large hole: no points there
    depth[10, 10] = 0.0          # a one-pixel hole: inpainted for the segmenter
    frame = RGBDFrame(v.frame.color, depth, v.frame.camera)
    res = label_frame(frame, CallableSegmenter(lambda im: v.labels.copy(), class_map=ROOM_CLASSES),
                      config=GPCPConfig(radius_px=0))
    holes = res.result.virtual.holes
    assert holes[45:55, 55:85].all() and not holes[10, 10] and res.result.virtual.inpainted[10, 10]
    assert res.result.virtual.index[10, 10] == -1
    assert (res.result.virtual_labels[holes] == -1).all()
    np.testing.assert_array_equal(res.cloud.fields["labels"], v.labels[res.cloud.fields["row"], res.cloud.fields["col"]])


def test_agreement_degrades_smoothly_with_pose_noise(view):
    seg = _colour_segmenter(view)
    means = []
    for noise_deg in (0.0, 1.0, 2.0, 4.0):
        scores = [label_frame(view.frame, seg, config=GPCPConfig(rotation_noise_deg=noise_deg,
                                                                 translation_noise_m=0.01 * noise_deg, seed=s)).report
                  for s in range(4)]
        means.append(np.mean([r["agreement_all"] for r in scores]))
        assert all(r["agreement"] > 0.98 for r in scores)  # the labels a point does get stay right
    assert means[0] == 1.0
    assert 0.95 < means[1] < 0.98 and 0.90 < means[2] < 0.95 and 0.82 < means[3] < 0.90
    assert all(np.diff(means) < 0) and all(np.abs(np.diff(means)) < 0.08)


def test_a_frame_without_valid_depth(view):
    empty = RGBDFrame(view.frame.color, np.zeros_like(view.frame.depth), view.frame.camera)
    res = label_frame(empty, _hash_segmenter())
    assert len(res.cloud) == 0 and res.report["labelled"] == 0.0 and res.report["hole_fraction"] == 1.0
    assert np.isnan(res.report["agreement"])


def test_points_outside_the_virtual_image_get_minus_one(view):
    cloud = view.cloud()
    turned = Rigid3.from_euler_zyx(0.0, np.deg2rad(20.0), 0.0)   # the virtual camera looks 20 degrees aside
    res = gpcp_label_cloud(cloud, view.frame.camera, _hash_segmenter(), virtual_from_cam=turned)
    inside = project_points(view.frame.camera, turned, cloud.xyz).valid
    assert 0.2 < inside.mean() < 0.9
    assert (res.labels[~inside] == -1).all()
    assert (res.labels[inside] >= 0).mean() > 0.98


def test_hidden_points_get_minus_one_not_the_label_of_their_pixel():
    cam = PinholeCamera(width=3, height=3, fx=2.0, fy=2.0, cx=1.0, cy=1.0)
    points = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 3.0], [0.5, 0.0, 1.0]])  # point 1 is behind point 0
    cloud = PointCloud(points, {"colors": np.array([[200, 0, 0], [0, 200, 0], [0, 0, 200]], np.uint8)})
    seg = CallableSegmenter(lambda im: np.full(im.shape[:2], 2, np.int32), class_map=ClassMap(("a", "b", "c")))
    res = gpcp_label_cloud(cloud, cam, seg, config=GPCPConfig(inpaint_max_hole_px=0))
    assert res.labels.tolist() == [2, -1, 2]
    assert res.confidence.tolist() == [1.0, 0.0, 1.0]


def test_occlusion_radius_hides_background_seen_through_foreground_gaps():
    cam = PinholeCamera(width=5, height=1, fx=1.0, fy=1.0, cx=2.0, cy=0.0)
    # a sparse foreground at z = 1 (every other pixel) in front of a dense background at z = 4
    fg = np.array([[-2.0, 0.0, 1.0], [0.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    bg = np.array([[x * 4.0, 0.0, 4.0] for x in (-2.0, -1.0, 0.0, 1.0, 2.0)])
    cloud = PointCloud(np.vstack([fg, bg]), {"colors": np.full((8, 3), 100, np.uint8)})
    seg = CallableSegmenter(lambda im: np.ones(im.shape[:2], np.int32), class_map=ClassMap(("bg", "thing")))
    see_through = gpcp_label_cloud(cloud, cam, seg).labels
    assert see_through.tolist() == [1, 1, 1, -1, 1, -1, 1, -1]
    occluded = gpcp_label_cloud(cloud, cam, seg, config=GPCPConfig(occlusion_radius_px=1)).labels
    assert occluded.tolist() == [1, 1, 1, -1, -1, -1, -1, -1]


def test_splat_fills_empty_pixels_without_covering_own_points():
    cam = PinholeCamera(width=4, height=1, fx=1.0, fy=1.0, cx=0.0, cy=0.0)
    points = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 2.0]])  # pixels 0 and 1; pixels 1..3 empty at radius 0
    colors = np.array([[10, 10, 10], [20, 20, 20]], np.uint8)
    v = render_virtual_image(cam, Rigid3.identity(), points, colors, radius_px=1, inpaint_max_hole_px=0)
    # pixel 1 keeps its own point although the nearer point 0 splats over it; pixel 2 is filled
    assert v.index.tolist() == [[0, 1, 1, -1]]
    assert v.holes.tolist() == [[False, False, False, True]]
    assert v.image[0, :, 0].tolist() == [10, 20, 20, 0]


def test_perturbation_is_seeded_and_follows_the_paper_chain():
    cfg = GPCPConfig(rotation_noise_deg=2.0, translation_noise_m=0.05, seed=7)
    a, b = perturbation(cfg), perturbation(cfg)
    assert a.allclose(b) and not a.allclose(perturbation(GPCPConfig(rotation_noise_deg=2.0, seed=8)))
    rng = np.random.default_rng(7)
    angles = np.deg2rad(rng.normal(0.0, 2.0, 3))
    rz, ry, rx = angles
    expected = Rigid3.from_euler_zyx(rz, ry, rx, translation=rng.normal(0.0, 0.05, 3))
    assert a.allclose(expected)


def test_png_render_uses_the_palette(tmp_path, view):
    res = label_frame(view.frame, CallableSegmenter(lambda im: view.labels.copy(), class_map=ROOM_CLASSES),
                      agreement=False)
    path = render_labels_png(tmp_path / "labels.png", res.cloud, res.cloud.fields["labels"], ROOM_CLASSES,
                             view.frame.camera, radius_px=0)
    image = read_image(path)
    np.testing.assert_array_equal(image, ROOM_CLASSES.colorize(view.labels))
    orbit = render_labels_png(tmp_path / "orbit.png", res.cloud, res.cloud.fields["labels"], ROOM_CLASSES,
                              view.frame.camera, view_from_cam=orbit_view(res.cloud.xyz))
    colours = {tuple(c) for c in read_image(orbit).reshape(-1, 3)}
    assert colours <= {tuple(c) for c in ROOM_CLASSES.colors} | {(255, 255, 255)}
    assert len(colours) >= 5


def test_config_round_trip_and_bad_inputs(tmp_path, view):
    cfg = GPCPConfig(rotation_noise_deg=1.5, radius_px=2)
    assert GPCPConfig.load(cfg.save(tmp_path / "gpcp.yaml")) == cfg
    assert GPCPConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValidationError, match="rotation_noise_deg"):
        GPCPConfig(rotation_noise_deg=-1.0)
    with pytest.raises(ValidationError, match="radius_px"):
        GPCPConfig(radius_px=-1)
    with pytest.raises(ValidationError, match="unknown keys"):
        GPCPConfig.from_dict({"radius": 1})
    seg = _hash_segmenter()
    with pytest.raises(ValidationError, match="not registered"):
        label_frame(RGBDFrame(view.frame.color, view.frame.depth, view.frame.camera, registered=False), seg)
    with pytest.raises(ValidationError, match="colors"):
        gpcp_label_cloud(PointCloud(np.ones((2, 3))), view.frame.camera, seg)
    bad = CallableSegmenter(lambda im: np.full(im.shape[:2], 1, np.int32), class_map=ClassMap(("only",)))
    with pytest.raises(ValidationError):
        label_frame(view.frame, bad)


def test_torchvision_deeplab_runs_end_to_end_untrained():
    from crossdomain.segmenters import get_segmenter

    scene = make_room_scene()
    frame = scene.views[0].frame
    small = RGBDFrame(frame.color[::2, ::2].copy(), frame.depth[::2, ::2].copy(), frame.camera.resized(80, 60))
    seg = get_segmenter("torchvision:deeplabv3_mobilenet_v3_large:random", class_map=ROOM_CLASSES)
    res = label_frame(small, seg)
    labels = res.cloud.fields["labels"]
    assert labels.shape == (80 * 60,) and labels.min() >= 0 and labels.max() < len(ROOM_CLASSES)
    assert res.report["agreement"] == 1.0  # the virtual image is the photo
