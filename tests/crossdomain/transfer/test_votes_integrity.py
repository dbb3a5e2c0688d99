"""A resumed or merged vote table never votes for the wrong points: fingerprints of the cloud,
the class map and each view; views counted once; ``min_votes`` a count of views under any weighting."""

import numpy as np
import pytest

from crossdomain.core import ClassMap, PointCloud, Rigid3, Segmentation
from crossdomain.core.errors import FileFormatError, ValidationError
from crossdomain.transfer.labels import TransferConfig, transfer_labels
from crossdomain.transfer.votes import VoteTable

from .test_transfer import CM, PaintedSegmenter, _photo, _view, painted_halves, two_planes


def _run(xyz, views, *, table=None, segmenter=None, config=TransferConfig(radius_px=0)):
    seg = segmenter or PaintedSegmenter({i: painted_halves() for i in range(len(views))})
    images = {v.name: _photo(i) for i, v in enumerate(views)}
    return transfer_labels(PointCloud(xyz), views, seg, images=images, config=config, table=table, progress=False)


def test_a_table_resumed_on_the_same_points_in_another_order_is_refused(tmp_path):
    xyz, _ = two_planes()
    first = _run(xyz, [_view("a")])
    first.table.save(tmp_path / "v.npz")
    shuffled = xyz[np.random.default_rng(0).permutation(len(xyz))]  # same count, same bounds
    with pytest.raises(ValidationError, match="another cloud .*same count and bounds.*point order"):
        _run(shuffled, [_view("a"), _view("b")], table=VoteTable.load(tmp_path / "v.npz"))
    moved = xyz + [0.0, 0.0, 0.5]
    with pytest.raises(ValidationError, match="another cloud .*other bounds"):
        _run(moved, [_view("b")], table=VoteTable.load(tmp_path / "v.npz"))
    # the same cloud resumes, and only the new view votes
    again = _run(xyz, [_view("a"), _view("b")], table=VoteTable.load(tmp_path / "v.npz"))
    assert [r.name for r in again.views] == ["b"] and again.table.views_done == ["a", "b"]


def test_a_re_posed_view_of_the_same_name_is_refused(tmp_path):
    xyz, _ = two_planes()
    _run(xyz, [_view("a")]).table.save(tmp_path / "v.npz")
    moved = _view("a", Rigid3.from_rotvec([0.0, 0.01, 0.0], [0.05, 0.0, 0.0]))
    with pytest.raises(ValidationError, match="view 'a' was voted with another camera or pose"):
        _run(xyz, [moved], table=VoteTable.load(tmp_path / "v.npz"))


def test_a_reordered_class_map_of_the_same_length_is_refused(tmp_path):
    xyz, _ = two_planes()
    _run(xyz, [_view("a")]).table.save(tmp_path / "v.npz")
    seg = PaintedSegmenter({0: painted_halves()})
    seg.class_map = ClassMap(("background", "right", "left"))
    with pytest.raises(ValidationError, match=r"classes are \['background', 'left', 'right'\]"):
        _run(xyz, [_view("b")], table=VoteTable.load(tmp_path / "v.npz"), segmenter=seg)


def test_adding_tables_that_share_a_view_is_refused():
    xyz, _ = two_planes()
    a = _run(xyz, [_view("a"), _view("b")]).table
    b = _run(xyz, [_view("b"), _view("c")]).table
    with pytest.raises(ValidationError, match=r"both tables hold the votes of views \['b'\]"):
        a + b
    c = _run(xyz, [_view("c")]).table
    merged = a + c
    assert merged.views_done == ["a", "b", "c"] and merged.views.max() == 3
    np.testing.assert_array_equal(merged.voters, a.voters + c.voters)


def test_one_confident_view_labels_what_it_sees_under_confidence_weighting():
    xyz, _ = two_planes()

    class Confident(PaintedSegmenter):
        def segment(self, image_rgb):
            return Segmentation(labels=painted_halves(), confidence=np.full((48, 64), 0.95, np.float32))

    res = _run(xyz, [_view("a")], segmenter=Confident({}), config=TransferConfig(radius_px=0, weighting="confidence"))
    seen = res.cloud.fields["views"] == 1
    assert seen.sum() > 1000 and (res.cloud.fields["labels"][seen] >= 1).all()
    np.testing.assert_allclose(res.cloud.fields["votes"][seen], 0.95, rtol=1e-6)
    # min_votes counts views: two are needed here, one saw each point
    two = _run(xyz, [_view("a")], segmenter=Confident({}),
               config=TransferConfig(radius_px=0, weighting="confidence", min_votes=2))
    assert (two.cloud.fields["labels"] == -1).all()
    with pytest.raises(ValidationError, match="min_votes"):
        TransferConfig(min_votes=0.5)


def test_loading_a_file_that_is_not_a_vote_table_says_what_was_expected(tmp_path):
    (tmp_path / "notes.npz").write_text("x y z\n1 2 3\n")
    with pytest.raises(FileFormatError, match=r"not a vote table; expected a vote table \(.npz\)") as err:
        VoteTable.load(tmp_path / "notes.npz")
    assert "pickle" not in str(err.value) and "\n" not in str(err.value)
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(FileFormatError, match="not a vote table"):
        VoteTable.load(tmp_path / "other.npz")


def test_a_table_without_fingerprints_is_refused_in_one_line(tmp_path):
    np.savez(tmp_path / "v1.npz", votes=np.zeros((3, 2)), views=np.zeros(3, np.int32), views_done=np.array(["a"]),
             format=np.array("crossdomain.VoteTable/1"))
    with pytest.raises(FileFormatError, match="older crossdomain, without the fingerprints") as err:
        VoteTable.load(tmp_path / "v1.npz")
    assert "\n" not in str(err.value)
