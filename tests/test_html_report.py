"""report.html: self-contained (every figure and video inline, nothing fetched), built from the files eval.py
writes, markup escaped; and, where Chromium is installed, opened in a real headless browser that decodes every
figure and video and draws a non-blank page."""

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from mjx_biped.eval import html_report

TABLE_MD = """| Configuration | Velocity MSE | Hip RMSE |
|---|---:|---:|
| config1 <b>seed0</b> | 0.0123 (beats paper) | 1.4 |
| *paper: Configuration 1* | 0.030900 |  |

Rows in *italics* are the paper's; definitions in `mjx_biped/eval/metrics.py`.
"""


def _png(path, seed):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot(np.random.default_rng(seed).normal(size=20))
    fig.savefig(path, dpi=60)
    plt.close(fig)


def _mp4(path):
    import imageio.v2 as imageio
    frames = np.zeros((10, 64, 96, 3), np.uint8)
    for k in range(10):
        frames[k, :, 8 * k:8 * k + 8] = 255   # a moving white bar
    with imageio.get_writer(path, fps=10, codec="libx264", macro_block_size=1, ffmpeg_log_level="error") as w:
        for f in frames:
            w.append_data(f)


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("eval_out")
    (d / "table1.md").write_text(TABLE_MD)
    (d / "figures").mkdir()
    _png(d / "figures" / "velocity.png", 0)
    _png(d / "figures" / "joints.png", 1)
    (d / "videos" / "config1").mkdir(parents=True)
    _mp4(d / "videos" / "config1" / "flat.mp4")
    (d / "run_info.json").write_text(json.dumps({"argv": ["eval.py", "--quick"], "git_commit": "abc123",
                                                 "versions": {"jax": "0.10.2"}, "seed": 0}))
    html_report.write(d, title="test report")
    return d


def test_page_is_self_contained_and_escaped(out_dir):
    page = (out_dir / "report.html").read_text()
    srcs = re.findall(r'src="([^"]*)"', page)
    assert len(srcs) == 3 and all(s.startswith("data:") for s in srcs)            # 2 figures + 1 video, inline
    assert not re.search(r'(href|src)="(https?:|file:|/)', page)
    assert "<b>seed0</b>" not in page and "&lt;b&gt;seed0&lt;/b&gt;" in page       # cell text escaped
    assert '<tr class="paper">' in page and "<em>italics</em>" in page
    assert page.count("<table>") == 2                                              # Table 1 + run info
    assert page.index("velocity.png") < page.index("joints.png")                   # figures in the paper's order
    assert "abc123" in page and "eval.py --quick" in page


def test_missing_table_is_a_named_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="table1.md"):
        html_report.write(tmp_path)


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--hide-scrollbars",
         "--virtual-time-budget=10000"]


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium)")
def test_chromium_plays_every_video_and_draws_the_page(out_dir, tmp_path):
    url = (out_dir / "report.html").as_uri()
    profile = ["--user-data-dir=" + str(tmp_path / "profile")]
    dom = subprocess.run([CHROMIUM, *FLAGS, *profile, "--dump-dom", url], capture_output=True, text=True,
                         timeout=180).stdout
    assert dom.count('data-ready="1"') == 3, re.findall(r'data-ready="[^"]*"', dom)
    assert "1.0 s, 96x64" in dom                                                   # the video's decoded size
    shot = tmp_path / "shot.png"
    subprocess.run([CHROMIUM, *FLAGS, *profile, "--window-size=1000,800", f"--screenshot={shot}", url],
                   capture_output=True, timeout=180)
    import matplotlib.image as mpimg
    img = mpimg.imread(shot)
    assert img.shape[:2] == (800, 1000) and img[..., :3].std() > 0.05              # not a blank page
