"""The browser view: one self-contained HTML file, checked as text and in a real browser.

The browser tests open the file in headless Chromium with every host name unresolvable
(so a file that needed the network would draw nothing), take a screenshot and count
pixels of the scene's colours: the buildings' greys, the chains' relay colours, the red
of a blocked hop. Each count is compared with a scene that lacks the thing counted.
"""

from __future__ import annotations

import base64
import dataclasses
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_opt._cli import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="Chromium is not installed (Debian: apt-get install chromium); the browser checks need it")

# URLs that the inlined Meshcat viewer mentions but that opening the file never fetches: an
# XML namespace, links in comments and console messages, the "WebXR not available" link, and
# the base of the WebXR controller models, loaded only when a VR controller joins a VR session.
_NOT_FETCHED = (
    "http://www.w3.org/",
    "https://developer.mozilla.org/",
    "https://beej.us/",
    "https://immersiveweb.dev/",
    "https://cdn.jsdelivr.net/npm/@webxr-input-profiles/assets@1.0/dist/profiles",
)
_ORANGE = "#ff7f0e"  # the second chain's relays (the palette of plot_scenario)


@pytest.fixture(scope="module")
def city():
    return ao.generate_city("downtown", seed=7)


@pytest.fixture(scope="module")
def delft():
    return ao.import_cityjson(ao.shipped_city("delft"))


# ----------------------------------------------------------------------------- the file


def _commands(html: str) -> list[bytes]:
    """The scene commands that StaticHtml inlines, as msgpack bytes."""
    return [base64.b64decode(b) for b in re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', html)]


def _paths(html: str) -> str:
    """All scene-tree text of the file's commands (path names are plain msgpack strings)."""
    return "\n".join(c.decode("utf-8", errors="replace") for c in _commands(html))


def test_generated_map_file_is_self_contained(city, tmp_path):
    coarse = ao.coarse_chain(city)
    out = tmp_path / "sub" / "view.html"
    html = ao.view(city, {"straight": ao.straight_chain(city), "coarse": coarse}, out)
    assert out.read_text(encoding="utf-8") == html
    assert html.lstrip().startswith("<!DOCTYPE html>") and "<title>Arm2Air view: downtown seed 7" in html
    # nothing loaded from elsewhere: no external scripts, styles, images or imports
    assert not re.search(r"<(script|img|iframe)[^>]*\ssrc\s*=", html, re.I)
    assert not re.search(r"<link\b", html, re.I)
    assert not re.search(r"@import|url\(\s*['\"]?https?:", html, re.I)
    urls = set(re.findall(r"https?://[^\s\"'<>)`\\]+", html))
    assert urls, "the viewer's code mentions some URLs; finding none means the pattern broke"
    fetched = sorted(u for u in urls if not u.startswith(_NOT_FETCHED))
    assert fetched == []
    # the scene itself is inlined: every building, the corridor, both chains
    commands = _commands(html)
    assert len(commands) > len(city.buildings) + 2 * city.relays
    names = _paths(html)
    assert names.count("/city/b0") >= 10
    assert "/corridor/altitude z 3 to 10 m" in names
    m = ao.evaluate(city, coarse.chain)
    assert f"/chains/coarse (coarse-grid): feasible, C_bot {m.c_bot_bps / 1e6:.2f} Mbps" in names
    assert "/chains/straight: INFEASIBLE" in names and "BLOCKED (no line of sight)" in names


def test_delft_file(delft, tmp_path):
    html = ao.view(delft, {"coarse": ao.coarse_chain(delft)}, tmp_path / "delft.html")
    names = _paths(html)
    assert names.count("/city/b") == len(delft.buildings)
    assert "delft.json (160 buildings)" in html


def test_animation_is_recorded(city):
    stages = [("straight line", ao.straight_chain(city)), ("coarse", ao.coarse_chain(city).chain)]
    html = ao.view(city, {}, animate=stages)
    anim = [c for c in _commands(html) if b"set_animation" in c[:40]]
    assert len(anim) == 1
    assert anim[0].count(b"/refinement/") == len(stages)  # one visibility track per stage
    assert b"set_animation" not in b"".join(_commands(ao.view(city, {})))


def test_result_of_another_scenario_is_refused(city, delft):
    delft_result = ao.coarse_chain(delft)
    with pytest.raises(ao.InputError, match=r"results\['r'\]\.chain\[0\]: is not the scenario's gateway"):
        ao.view(city, {"r": delft_result})
    fewer = ao.generate_city("downtown", seed=7, relays=5)
    with pytest.raises(ao.InputError, match=r"results\['five'\]\.chain: has 5 relays; the scenario has N=7"):
        ao.view(city, {"five": ao.coarse_chain(fewer)})
    moved = ao.straight_chain(city)
    moved[-1, 2] += 0.01
    with pytest.raises(ao.InputError, match=r"animate\[1\] \(b\)\.chain\[8\]: is not the scenario's target"):
        ao.view(city, {}, animate=[("a", ao.straight_chain(city)), ("b", moved)])
    with pytest.raises(ao.InputError, match=r"results\['six'\]\.chain: has 4 relays"):
        ao.view(city, {"six": ao.straight_chain(fewer)[:6]})  # 6 points: neither N+2 nor N
    empty = ao.Result("x", ao.Status.FAILED, None, None)
    with pytest.raises(ao.InputError, match=r"results\['x'\].*holds no chain"):
        ao.view(city, {"x": empty})


# ----------------------------------------------------------------------------- command line


def test_cli_view_and_errors(city, tmp_path, capsys):
    scn_path = ao.save_scenario(city, tmp_path / "s.json")
    ao.coarse_chain(city).to_json(tmp_path / "coarse.json")
    out = tmp_path / "v.html"
    assert main(["view", str(scn_path), str(tmp_path / "coarse.json"), "--straight-line", "--animate",
                 "--out", str(out)]) == 0
    assert "2 chains, refinement of coarse in 2 stages" in capsys.readouterr().out
    assert b"set_animation" in b"".join(_commands(out.read_text(encoding="utf-8")))

    other = ao.generate_city("grid", seed=3)
    ao.coarse_chain(other).to_json(tmp_path / "other.json")
    for argv, expected in (
        ([str(tmp_path / "other.json")], "error: results['other'].chain[0]: is not the scenario's gateway"),
        ([str(tmp_path / "missing.json")], "error: file: does not exist"),
    ):
        assert main(["view", str(scn_path), *argv, "--out", str(tmp_path / "x.html")]) == 2
        err = capsys.readouterr().err
        assert err.startswith(expected) and err.count("\n") == 1
    assert not (tmp_path / "x.html").exists()


def test_cli_help(capsys):
    for command, words in (("view", ("RESULT", "--straight-line", "--animate", "--out")),
                           ("demo", ("delft", "--out", "--time-limit"))):
        assert main([command, "--help"]) == 0
        text = capsys.readouterr().out
        assert all(w in text for w in words)


@pytest.mark.slow  # imports Delft and runs the arm2air pipeline (corridors, MI, NLP)
def test_cli_demo_delft(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "delft", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for name in ("view.html", "delft.png", "result.json", "delft.json"):
        assert str(out / name) in printed and (out / name).stat().st_size > 1000
    result = ao.Result.load(out / "result.json")
    scn = ao.load_scenario(out / "delft.json")
    assert result.feasible and result.chain.shape == (9, 3) and scn.relays == 7
    assert f"/chains/arm2air: {result.status.value}, C_bot" in _paths((out / "view.html").read_text(encoding="utf-8"))


# ----------------------------------------------------------------------------- in a browser


def _screenshot(html_path: Path, png: Path, budget_ms: int = 2500) -> np.ndarray:
    with tempfile.TemporaryDirectory() as profile:
        cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               # software WebGL (no GPU here); plain --use-gl=swiftshader draws a blank page
               "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
               "--host-resolver-rules=MAP * ~NOTFOUND",  # no network: nothing resolves
               f"--user-data-dir={profile}", f"--screenshot={png}", "--window-size=1024,768",
               f"--virtual-time-budget={budget_ms}", html_path.resolve().as_uri()]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and png.exists(), done.stderr[-2000:]
    import matplotlib.image

    return matplotlib.image.imread(png)[..., :3].astype(float)


def _hsv(img: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(np.clip(img, 0.0, 1.0))
    return hsv[..., 0] * 360.0, hsv[..., 1], hsv[..., 2]


def _counts(img: np.ndarray) -> dict[str, int]:
    """Pixels of each scene colour. Shading changes a colour's brightness, not its hue."""
    from matplotlib.colors import to_rgb, rgb_to_hsv

    h, s, v = _hsv(img)
    orange_hue = rgb_to_hsv(to_rgb(_ORANGE))[0] * 360.0
    return {
        "background": int(np.count_nonzero(img.min(axis=-1) > 0.97)),
        # building walls and roofs: grey, darker than the ground, its edges and the outlines
        "building": int(np.count_nonzero((s < 0.10) & (v > 0.12) & (v < 0.60))),
        "orange": int(np.count_nonzero((s > 0.6) & (v > 0.5) & (np.abs(h - orange_hue) < 10))),
        "red": int(np.count_nonzero((s > 0.6) & (v > 0.4) & ((h < 8) | (h > 350)))),
    }


@needs_chromium
def test_generated_map_draws_in_chromium(city, tmp_path):
    shots = Path(tmp_path)
    coarse = ao.coarse_chain(city)
    ao.view(city, {"straight": ao.straight_chain(city), "coarse": coarse}, shots / "full.html")
    empty = dataclasses.replace(city, buildings=())
    ao.view(empty, {}, shots / "empty.html")
    full = _counts(_screenshot(shots / "full.html", shots / "full.png"))
    bare = _counts(_screenshot(shots / "empty.html", shots / "empty.png"))
    assert full["background"] < 0.8 * 1024 * 768  # the page drew a scene, not only white
    assert full["building"] > 20_000 and bare["building"] < 500
    assert full["orange"] > 100 and bare["orange"] == 0  # the coarse chain's relays


@needs_chromium
def test_delft_draws_in_chromium(delft, tmp_path):
    ao.view(delft, {"straight": ao.straight_chain(delft), "coarse": ao.coarse_chain(delft)}, tmp_path / "d.html")
    counts = _counts(_screenshot(tmp_path / "d.html", tmp_path / "d.png"))
    assert counts["building"] > 50_000
    assert counts["orange"] > 100
    assert ao.evaluate(delft, ao.straight_chain(delft)).hop_los.sum() < delft.n_hops
    assert counts["red"] > 50  # the straight line's blocked hops


@pytest.mark.slow  # a playing animation keeps the page busy: virtual time runs near real time
@needs_chromium
def test_animation_plays_in_chromium(city, tmp_path):
    stages = [("straight line", ao.straight_chain(city)), ("coarse", ao.coarse_chain(city).chain)]
    ao.view(city, {}, tmp_path / "a.html", animate=stages)
    first = _screenshot(tmp_path / "a.html", tmp_path / "a0.png", budget_ms=500)
    second = _screenshot(tmp_path / "a.html", tmp_path / "a1.png", budget_ms=2000)  # stage 2 from 1.5 s
    changed = np.abs(first - second).sum(axis=-1) > 0.1
    assert changed.sum() > 200  # the chain moved from the first stage to the second
    ys, xs = np.nonzero(changed)
    assert ys.min() > 50 and ys.max() < 718  # ... around the chain, not the whole page


# ----------------------------------------------------------------------------- big cities


def _grid_city(nx: int, ny: int) -> ao.Scenario:
    """nx * ny box blocks of 6 m on a 10 m grid (streets of 4 m), the endpoints in two streets."""
    blocks = tuple(ao.Building.box([10.0 * i + 2, 10.0 * j + 2, 0.0], [10.0 * i + 8, 10.0 * j + 8, 4.0 + (i + j) % 9])
                   for i in range(nx) for j in range(ny))
    return ao.Scenario(gateway=[10.0, 10.0 * (ny // 2), 15.0], target=[60.0, 10.0 * (ny // 2), 15.0],
                       buildings=blocks, workspace=ao.Workspace([0, 0, 0], [10.0 * nx, 10.0 * ny, 20.0], 14.0, 16.0),
                       relays=4, r_max=13.5, d_safe=1.5)


def test_a_big_city_is_merged_and_coarse_beyond_the_chains_reach(tmp_path):
    from arm2air_opt.viz._view_city import NAMED_MAX

    big = _grid_city(60, 25)
    assert len(big.buildings) > NAMED_MAX
    chain = ao.straight_chain(big)
    names = _paths(ao.view(big, {"straight": chain}))
    named = set(re.findall(r"/city/b(\d+) ", names))
    # every building near the chain (within r_max of its box) is drawn in full and named
    lo, hi = chain.min(axis=0) - big.r_max, chain.max(axis=0) + big.r_max
    near = {i for i, b in enumerate(big.buildings)
            if np.all(b.aabb[0][:2] <= hi[:2]) and np.all(b.aabb[1][:2] >= lo[:2])}
    assert near and near <= {int(i) for i in named}
    # the rest as boxes in a few merged meshes, every building drawn once
    merged = [int(n) for n in re.findall(r"/city/beyond reach \(boxes\)/(\d+) buildings", names)]
    assert 0 < len(merged) <= 8 and len(named) + sum(merged) == len(big.buildings)
    small = _grid_city(30, 25)  # a city of the same blocks at most NAMED_MAX: each one named
    assert len(set(re.findall(r"/city/b(\d+) ", _paths(ao.view(small, {}))))) == len(small.buildings)


def test_merged_buildings_keep_their_shape():
    from arm2air_opt.viz._view_city import box_shells, face_shells

    b = ao.Building((ao.Box([0, 0, 0], [2, 3, 4]), ao.ConvexPolytope([[5, 0, 0], [7, 0, 0], [6, 2, 0], [6, 1, 3]])))
    verts, tris = box_shells(np.array([[0.0, 0, 0]]), np.array([[2.0, 3, 4]]))
    assert tris.shape == (10, 3) and verts[tris].min(axis=(0, 1)).tolist() == [0, 0, 0]
    area = 0.5 * np.linalg.norm(np.cross(verts[tris[:, 1]] - verts[tris[:, 0]], verts[tris[:, 2]] - verts[tris[:, 0]]),
                                axis=1).sum()
    assert area == pytest.approx(2 * 3 + 2 * (2 * 4 + 3 * 4))  # the box's surface without its bottom
    verts, tris, faces = face_shells([b])
    assert len(faces) == 5 + 3 and verts[tris].reshape(-1, 3).max(axis=0).tolist() == [7, 3, 4]
