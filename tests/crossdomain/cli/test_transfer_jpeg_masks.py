"""``crossdomain transfer --segmenter masks:DIR`` with JPEG masks as photogrammetry tools write
them: grey masks saved in colour, with tinted specks along the edges."""

import numpy as np

from crossdomain.io import read_cloud
from crossdomain.synthetic.bridge import BRIDGE_CLASSES

from ..segmenters.test_mask_values import tinted_jpeg
from .test_transfer_cli import _run, survey  # noqa: F401  (the module fixture)


def test_jpeg_masks_with_colour_noise_on_their_edges_label_the_cloud(survey, capsys, tmp_path):  # noqa: F811
    d, scene = survey
    deck = BRIDGE_CLASSES.names.index("deck")
    masks = tmp_path / "masks"
    masks.mkdir()
    for i, v in enumerate(scene.views):
        tinted_jpeg(masks / f"{v.name}.jpg", np.where(v.mask == deck, 255, 0).astype(np.uint8), specks=400, seed=i)
    for values in ([], ["--mask-values", "binary"]):
        out = tmp_path / "deck.ply"
        code, io = _run(capsys, "--cloud", d / "cloud.ply", "--rig", d / "rig.json", "--images", d / "photos",
                        "--segmenter", f"masks:{masks}", "--classes", "background,deck", "--out", out, "--no-report",
                        *values)
        assert code == 0, io.err                        # was: "a colour JPEG (its channels differ by up to ...)"
        [line] = [s for s in io.out.splitlines() if s.startswith("masks:")]
        assert f"of {len(scene.views)} JPEG masks were ambiguous" in line and "decided on their luminance" in line
        labels = read_cloud(out).fields["labels"]
        truth = scene.cloud.fields["labels"] == deck
        assert (labels == 1).sum() > 100 and (truth[labels == 1]).mean() > 0.95
        assert (labels[truth & (labels >= 0)] == 1).mean() > 0.9
