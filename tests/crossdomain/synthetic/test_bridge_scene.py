import numpy as np
import pytest

from crossdomain.geometry import project_points, render_labels, visible
from crossdomain.synthetic.bridge import ABUTMENT, COLUMN, DECK, RAILING, BridgeSceneConfig, make_bridge_scene

CFG = BridgeSceneConfig(density_per_m2=20.0, vegetation_clumps=4, vegetation_points=200, image_width=160,
                        image_height=120, focal_px=115.0, scan_positions_xy=((-9.0, -11.0), (0.0, -12.5)),
                        yaw_offsets_deg=(-28.0, 28.0))


@pytest.fixture(scope="module")
def scene():
    return make_bridge_scene(CFG)


def test_scene_has_every_class_and_consistent_fields(scene):
    cloud = scene.cloud
    labels = cloud.fields["labels"]
    assert set(np.unique(labels)) == {0, ABUTMENT, DECK, RAILING, COLUMN}
    np.testing.assert_allclose(np.linalg.norm(cloud.fields["normals"], axis=1), 1.0, atol=1e-5)
    assert cloud.fields["colors"].dtype == np.uint8
    assert len(scene.views) == 4 and {v.scan_index for v in scene.views} == {0, 1}


def test_masks_are_the_surfaces_each_pixel_sees(scene):
    labels = scene.cloud.fields["labels"]
    for k, v in enumerate(scene.views):
        assert v.image.shape == (120, 160, 3) and (v.mask > 0).mean() > 0.1
        # a sample the view really sees lies in a pixel of its own class, but for the pixels its
        # surface covers only partly (the centre ray decides): most of a thin rail's pixels, the
        # edges of a column (10 px wide here, its samples crowd at the silhouette)
        seen = scene.visible(k)
        proj = project_points(v.camera, v.cam_from_world, scene.cloud.xyz)
        agree = v.mask[proj.rows[seen], proj.cols[seen]] == labels[seen]
        assert seen.sum() > 1000 and agree.mean() > 0.93
        for c in (0, ABUTMENT, DECK):
            assert agree[labels[seen] == c].mean() > 0.95
        # no holes: each row of a column's silhouette is one run of pixels, however sparse its
        # sample (the splatted masks had holes wherever the sample was thinner than the splat)
        column = v.mask == COLUMN
        for row in column[column.any(axis=1)]:
            assert np.count_nonzero(np.diff(row.astype(int))) <= 4    # at most two columns side by side
    # the radius-0 z-buffer of the cloud agrees with the mask wherever its winner is truly seen
    v = scene.views[0]
    rendered = render_labels(v.camera, v.cam_from_world, scene.cloud.xyz, labels, radius_px=0)
    zb_winner_seen = rendered >= 0
    assert (rendered[zb_winner_seen] == v.mask[zb_winner_seen]).mean() > 0.9


def test_deck_top_and_column_backs_face_away_from_every_photo(scene):
    xyz, labels, normals = scene.cloud.xyz, scene.cloud.fields["labels"], scene.cloud.fields["normals"]
    away = np.ones(len(xyz), bool)
    for v in scene.views:
        away &= np.einsum("ij,ij->i", normals, v.cam_from_world.center - xyz) < 0
    deck_top = (labels == DECK) & (normals[:, 2] > 0.9)
    assert deck_top.sum() > 100 and away[deck_top].all()
    column = labels == COLUMN
    assert 0.2 < away[column].mean() < 0.6  # the far side of every column
    # and the z-buffer agrees for the densely seen part: almost none of them passes visibility
    for v in scene.views:
        seen = visible(v.camera, v.cam_from_world, xyz, radius_px=2) & project_points(v.camera, v.cam_from_world, xyz).valid
        assert seen[deck_top].mean() < 0.02


def test_same_seed_same_scene_and_bad_config():
    a = make_bridge_scene(BridgeSceneConfig(density_per_m2=5, vegetation_clumps=1, scan_positions_xy=((0.0, -12.0),),
                                            yaw_offsets_deg=(0.0,), image_width=40, image_height=30, focal_px=30))
    b = make_bridge_scene(BridgeSceneConfig(density_per_m2=5, vegetation_clumps=1, scan_positions_xy=((0.0, -12.0),),
                                            yaw_offsets_deg=(0.0,), image_width=40, image_height=30, focal_px=30))
    np.testing.assert_array_equal(a.cloud.xyz, b.cloud.xyz)
    np.testing.assert_array_equal(a.views[0].image, b.views[0].image)
    with pytest.raises(ValueError, match="density_per_m2"):
        BridgeSceneConfig(density_per_m2=0)
