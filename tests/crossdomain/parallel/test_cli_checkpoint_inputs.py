"""A ``--checkpoint`` folder is refused, in one line, when the segmenter behind the command changed:
another SPEC, the same file with other code, other ``--classes``, ``--remap`` or ``--mask-values``
(in-process runs and ``--tile-size``)."""

import json

import numpy as np
import pytest

from crossdomain.cli.main import main
from crossdomain.io import read_image, write_image
from crossdomain.io.cameras import read_rig, write_rig

#: Colour thresholds (background, red, blue) with the classes as the callable's own attribute.
SEGMENTER = """
import numpy as np
from crossdomain.core.classmap import ClassMap

def segment(image):
    return (image[..., 0] > {red}).astype(np.int32) + (image[..., 2] > 150).astype(np.int32)

segment.class_map = ClassMap(("background", "red", "blue"))
"""


@pytest.fixture(scope="module")
def survey(tmp_path_factory, write_survey):
    d = write_survey(tmp_path_factory.mktemp("ckin"), "cloud.laz", {})
    write_rig(d / "rig.json", read_rig(d / "rig.json").views[:3])   # 3 views are enough here
    (d / "segA.py").write_text(SEGMENTER.format(red=110))
    (d / "segB.py").write_text(SEGMENTER.format(red=60))
    (d / "masks").mkdir()
    for photo in sorted((d / "photos").iterdir())[:3]:
        image = read_image(photo)
        write_image(d / "masks" / photo.name, ((image[..., 0] > 110) + (image[..., 2] > 150)).astype(np.uint8))
    return d


def _args(d, ck, *extra, seg="segA.py"):
    return ["transfer", "--cloud", str(d / "cloud.laz"), "--rig", str(d / "rig.json"), "--images", str(d / "photos"),
            "--out", str(ck.parent / "out.laz"), "--no-progress", "--no-report", "--checkpoint", str(ck),
            *(["--segmenter", f"python:{d / seg}:segment"] if seg else []), *extra]


def _refused(capsys, args) -> str:
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()   # (--tile-size says first how it tiled the cloud)
    assert "Traceback" not in "".join(err) and [line for line in err if "error" in line] == err[-1:], err
    assert "--checkpoint" in err[-1] and "segmenter differ" in err[-1], err
    return err[-1]


@pytest.mark.parametrize("tiled", [[], ["--tile-size", "4"]], ids=["in-memory", "tiled"])
def test_another_segmenter_file_or_class_list_is_refused(survey, tmp_path, capsys, tiled):
    ck = tmp_path / "ck"
    base = ["--classes", "background,red,blue", *tiled]
    assert main(_args(survey, ck, *base)) == 0
    labels = (tmp_path / "out.laz").read_bytes()
    _refused(capsys, _args(survey, ck, *base, seg="segB.py"))
    _refused(capsys, _args(survey, ck, "--classes", "background,paint,sky", *tiled))
    assert main(_args(survey, ck, *base)) == 0            # the same command resumes (nothing left to do)
    assert (tmp_path / "out.laz").read_bytes() == labels


def test_the_same_file_with_other_code_is_refused(survey, tmp_path, capsys):
    seg = tmp_path / "seg.py"
    seg.write_text(SEGMENTER.format(red=110))
    ck = tmp_path / "ck"
    args = _args(survey, ck, "--segmenter", f"python:{seg}:segment", seg=None)
    assert main(args) == 0
    seg.write_text(SEGMENTER.format(red=60))
    _refused(capsys, args)


def test_another_remap_is_refused(survey, tmp_path, capsys):
    ck = tmp_path / "ck"
    red, blue = tmp_path / "red.json", tmp_path / "blue.json"
    red.write_text(json.dumps({"red": "paint"}))
    blue.write_text(json.dumps({"blue": "paint"}))
    assert main(_args(survey, ck, "--classes", "background,paint", "--remap", str(red))) == 0
    _refused(capsys, _args(survey, ck, "--classes", "background,paint", "--remap", str(blue)))


def test_other_mask_values_or_an_edited_mask_are_refused(survey, tmp_path, capsys):
    ck = tmp_path / "ck"
    masks = tmp_path / "masks"
    masks.mkdir()
    for f in (survey / "masks").iterdir():
        (masks / f.name).write_bytes(f.read_bytes())
    base = ["--segmenter", f"masks:{masks}", "--classes", "background,red,blue"]
    assert main(_args(survey, ck, *base, "--mask-values", "0=background,1=red,2=blue", seg=None)) == 0
    _refused(capsys, _args(survey, ck, *base, "--mask-values", "0=background,1=blue,2=red", seg=None))
    first = sorted(masks.iterdir())[0]
    write_image(first, np.zeros_like(read_image(first)))
    _refused(capsys, _args(survey, ck, *base, "--mask-values", "0=background,1=red,2=blue", seg=None))
