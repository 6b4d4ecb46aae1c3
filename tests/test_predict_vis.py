"""`zoo predict vis=maps`: the overlay beside the quality, angle and width maps; the result says what a
grasp's quality is; an unknown vis= is refused before anything is written."""
import json

import cv2
import numpy as np

from test_pictures import _ggcnn_checkpoint


def test_vis_maps_draws_the_maps_and_the_result_says_what_quality_is(tmp_path, capsys):
    from zoo.cli import main

    _, ckpt = _ggcnn_checkpoint(tmp_path)
    depth = np.full((90, 130), 0.6, np.float32)
    depth[30:60, 40:90] = 0.55
    np.save(tmp_path / "depth.npy", depth)
    rc = main(["predict", f"ckpt={ckpt}", f"input={tmp_path / 'depth.npy'}", f"output={tmp_path / 'maps.png'}", "vis=maps"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    result = json.loads(out.out[out.out.index("{"):])
    assert "not a probability" in result["quality"] and "exceed 1" in result["quality"]
    picture = cv2.imread(str(tmp_path / "maps.png"))
    assert picture is not None and picture.shape[1] > 3 * picture.shape[0]      # grasps + three maps side by side
    rc = main(["predict", f"ckpt={ckpt}", f"input={tmp_path / 'depth.npy'}", f"output={tmp_path / 'x.png'}", "vis=heat"])
    assert rc == 2 and "vis" in capsys.readouterr().err and not (tmp_path / "x.png").exists()
