"""Starting the console: taken ports, the banner's links, Reset's new recording, the REST
intruder default, rounded JSON floats, and the georeferenced background (file → map)."""

from __future__ import annotations

import io
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
from conftest import make_action_sim, poll_until
from fastapi.testclient import TestClient

import console.server.app as app
from console.agents.geodesy import DEFAULT_ORIGIN, GeoOrigin
from console.cli import main
from console.commands import INTRUDER_HEADING_DEG, AddIntruder, Reset
from console.server.api import create_app
from console.server.api.rounding import rounded
from console.server.runner import Runner, mcap_recorder_factory
from console.server.ui.background import (
    BackgroundError,
    load_background,
    parse_world_file,
    write_world_file,
)


@pytest.fixture
def taken() -> Iterator[int]:
    """A loopback port some other program is listening on."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield int(s.getsockname()[1])


@pytest.mark.parametrize("which", ["port", "api_port"])
def test_a_taken_port_is_an_error_naming_it_and_nothing_runs(which: str, taken: int) -> None:
    runner = Runner(make_action_sim(), paused=True)
    kw = {"port": 0, "api_port": 0, which: taken}
    before = {t.name for t in threading.enumerate()}
    with pytest.raises(app.PortInUseError, match=f"port {taken} on 127.0.0.1 is taken"):
        app.ConsoleServer(runner, **kw).start()
    assert not runner.running
    assert {t.name for t in threading.enumerate()} - before <= {"cbpa-ui"} | before


def test_cli_serve_on_a_taken_port_says_which(taken: int,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", "--scenario", "demo", "--no-record", "--port", str(taken),
                 "--api-port", "0"]) == 2
    err = capsys.readouterr().err
    assert f"--port (UI) port {taken} on 127.0.0.1 is taken" in err
    assert "Traceback" not in err


def test_every_banner_link_answers_and_reset_prints_the_new_recording(
        tmp_path: Path) -> None:
    runner = Runner(make_action_sim(), paused=True,
                    recorder_factory=mcap_recorder_factory(tmp_path))
    lines: list[str] = []
    stop = threading.Event()
    done = threading.Event()

    def run() -> None:
        try:
            app.serve(runner, port=0, api_port=0, announce=lines.append, stop_event=stop)
        finally:
            done.set()

    threading.Thread(target=run, daemon=True).start()
    try:
        poll_until(lambda: any(ln.startswith("Ctrl-C") for ln in lines), "the banner", 60)
        urls = [w for ln in lines for w in ln.replace("(", " ").replace(")", " ").split()
                if w.startswith("http://")]
        assert len(urls) == 3, lines
        for url in urls:
            assert httpx.get(url, timeout=30).status_code == 200, url
        index = httpx.get(urls[1], timeout=30).json()
        assert "/api/state" in index["endpoints"] and index["docs"] == "/docs"
        first = runner.recording
        runner.submit(Reset(seed=4)).result(30)
        poll_until(lambda: any("reset" in ln and "seed 4" in ln for ln in lines),
                   "the reset's line", 30)
        line = next(ln for ln in lines if "reset" in ln)
        assert str(runner.recording) in line and str(first) not in line
        assert Path(str(runner.recording)).name.startswith("demo-seed4-")
    finally:
        stop.set()
        done.wait(30)


def test_rest_intruder_heading_defaults_to_the_consoles(runner: Runner) -> None:
    client = TestClient(create_app(runner))
    assert client.post("/api/intruders", json={"x": 1.0, "y": 2.0}).status_code == 200
    got = runner.sim.scenario.intruders[-1]
    assert got["heading"] == INTRUDER_HEADING_DEG == AddIntruder(x=0, y=0).heading == 180.0
    assert client.post("/api/commands", json={"kind": "add_intruder", "x": 3.0,
                                              "y": 4.0}).status_code == 200
    assert runner.sim.scenario.intruders[-1]["heading"] == 180.0


def test_json_floats_are_rounded(runner: Runner) -> None:
    assert rounded({"t": 6.6000000000000005, "z": [0.1 + 0.2, 1e-20, -2.5e7],
                    "n": 3, "s": "x", "b": True}) == {"t": 6.6, "z": [0.3, 1e-20, -2.5e7],
                                                      "n": 3, "s": "x", "b": True}
    assert rounded(42.35801234567891) == 42.3580123457
    runner.submit(Reset(seed=0)).result(10)
    from console.commands import Step

    runner.submit(Step(ticks=66)).result(30)
    assert repr(runner.latest_snapshot()["t"]) != "6.6"  # the sum of 66 ticks carries noise
    body = TestClient(create_app(runner)).get("/api/state").text
    assert '"t":6.6,' in body


# -- background ---------------------------------------------------------------------------

def _png(path: Path, w: int = 40, h: int = 20) -> Path:
    from PIL import Image

    img = np.zeros((h, w, 3), np.uint8)
    img[:, : w // 2] = (255, 0, 0)  # west half red
    img[: h // 2, :, 2] = 255  # north half blue
    Image.fromarray(img).save(path)
    return path


def test_world_file_parsing_and_its_refusals() -> None:
    wf = parse_world_file("0.5\n0\n0\n-0.5\n100.25\n199.75\n")
    assert (wf.a, wf.e, wf.c, wf.f) == (0.5, -0.5, 100.25, 199.75)
    for text, why in (("1\n0\n0\n-1\n5\n", "6 numbers"), ("1\n0\n0\n-1\n5\nx\n", "number"),
                      ("0\n0\n0\n-1\n5\n6\n", "pixel size"),
                      ("1\n0.1\n0\n-1\n5\n6\n", "rotated"),
                      ("1\n0\n0\n-1\nnan\n6\n", "finite")):
        with pytest.raises(BackgroundError, match=why):
            parse_world_file(text)


def test_png_with_a_local_world_file_lands_on_its_metres(tmp_path: Path) -> None:
    png = _png(tmp_path / "chart.png")
    write_world_file(tmp_path / "chart.pgw", west=-100.0, north=50.0, pixel_x=5.0,
                     pixel_y=5.0)
    bg = load_background(png, DEFAULT_ORIGIN, frame="local")
    assert bg.extent == pytest.approx((-100.0, -50.0, 100.0, 50.0))
    assert bg.image.shape == (20, 40, 3)
    assert tuple(bg.image[0, 0]) == (255, 0, 255) and tuple(bg.image[-1, -1]) == (0, 0, 0)


def test_png_in_degrees_is_placed_through_the_origin(tmp_path: Path) -> None:
    origin = GeoOrigin(42.358, -71.087)
    png = _png(tmp_path / "chart.png")
    # 0.001° × 0.001° pixels, the image's centre on the origin
    write_world_file(tmp_path / "chart.pgw", west=-71.087 - 0.02, north=42.358 + 0.01,
                     pixel_x=0.001, pixel_y=0.001)
    bg = load_background(png, origin)  # degrees: the default for a world file
    x0, y0, x1, y1 = bg.extent
    assert bg.centre == pytest.approx((0.0, 0.0), abs=2.0)
    assert y1 - y0 == pytest.approx(0.02 * 111_090, rel=3e-3)  # 0.02° of latitude
    assert x1 - x0 == pytest.approx(0.04 * 111_320 * np.cos(np.radians(42.358)), rel=3e-3)


def test_a_geotiff_reads_its_own_tags(tmp_path: Path) -> None:
    from PIL import Image, TiffImagePlugin

    origin = GeoOrigin(42.358, -71.087)
    info = TiffImagePlugin.ImageFileDirectory_v2()
    info[33550] = (0.001, 0.001, 0.0)
    info[33922] = (0.0, 0.0, 0.0, -71.107, 42.368, 0.0)  # top-left corner (PixelIsArea)
    info[34735] = (1, 1, 0, 2, 1024, 0, 1, 2, 1025, 0, 1, 1)  # geographic, PixelIsArea
    img = Image.fromarray(np.full((20, 40, 3), 200, np.uint8))
    img.save(tmp_path / "chart.tif", tiffinfo=info)
    bg = load_background(tmp_path / "chart.tif", origin)
    assert bg.centre == pytest.approx((0.0, 0.0), abs=2.0)
    assert bg.extent[3] - bg.extent[1] == pytest.approx(0.02 * 111_090, rel=3e-3)


def test_bad_backgrounds_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(BackgroundError, match="no such file"):
        load_background(tmp_path / "none.png", DEFAULT_ORIGIN)
    png = _png(tmp_path / "a.png")
    with pytest.raises(BackgroundError, match="no world file beside it"):
        load_background(png, DEFAULT_ORIGIN)
    (tmp_path / "b.png").write_bytes(b"not a png")
    with pytest.raises(BackgroundError, match="not an image"):
        load_background(tmp_path / "b.png", DEFAULT_ORIGIN)
    write_world_file(tmp_path / "a.pgw", west=300_000.0, north=4_690_000.0, pixel_x=1.0,
                     pixel_y=1.0)  # UTM metres read as degrees
    with pytest.raises(BackgroundError, match="not longitudes and latitudes"):
        load_background(png, DEFAULT_ORIGIN)
    with pytest.raises(BackgroundError, match="km from the scenario's origin"):
        load_background(png, DEFAULT_ORIGIN, frame="local")
    Image = pytest.importorskip("PIL.Image")
    buf = io.BytesIO()
    Image.new("RGB", (4, 4)).save(buf, format="TIFF")
    (tmp_path / "plain.tif").write_bytes(buf.getvalue())
    with pytest.raises(BackgroundError, match="without GeoTIFF tags"):
        load_background(tmp_path / "plain.tif", DEFAULT_ORIGIN)


def test_cli_refuses_a_bad_background_before_starting(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    served: list[object] = []
    monkeypatch.setattr(app, "serve", lambda runner, **kw: served.append(kw))
    assert main(["serve", "--scenario", "demo", "--no-record", "--background",
                 str(tmp_path / "chart.png")]) == 2
    assert "--background: " in capsys.readouterr().err and served == []
    png = _png(tmp_path / "chart.png")
    write_world_file(tmp_path / "chart.pgw", west=-100.0, north=50.0, pixel_x=5.0,
                     pixel_y=5.0)
    assert main(["serve", "--scenario", "demo", "--no-record", "--background", str(png),
                 "--background-frame", "local"]) == 0
    assert served[0]["background"].extent == pytest.approx((-100.0, -50.0, 100.0, 50.0))


def test_the_replay_viewer_on_a_taken_port_says_which(taken: int, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    from test_replay import record

    log = record(tmp_path / "run.mcap", ticks=5)
    assert main(["replay", str(log), "--port", str(taken)]) == 2
    err = capsys.readouterr().err
    assert f"--port (replay viewer) port {taken} on 127.0.0.1 is taken" in err
