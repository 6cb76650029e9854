"""Live sources (stcmot.live): a stream served on the loopback interface by the test itself
(MJPEG over HTTP, read by OpenCV's FFmpeg back end), tracked as its frames arrive."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from stcmot import load_sequences
from stcmot.cli import main
from stcmot.live import is_live_source, live_name
from stcmot.synth import SynthConfig, synthesize


@pytest.fixture(scope="module")
def jpegs(tmp_path_factory):
    import cv2

    root = tmp_path_factory.mktemp("live")
    synthesize(root, SynthConfig(sequences=1, frames=30, size=(192, 128), seed=5))
    seq = load_sequences(root)[0]
    return [cv2.imencode(".jpg", seq.read_frame(f))[1].tobytes() for f in range(1, 31)]


class _Stream:
    """An MJPEG stream on 127.0.0.1: ``frames`` once (or forever, cycling), ``fps`` at most."""

    def __init__(self, frames, *, forever=False, fps=200.0):
        frames_, forever_, pause = frames, forever, 1.0 / fps

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_GET(self):
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                i = 0
                try:
                    while i < len(frames_) or forever_:
                        b = frames_[i % len(frames_)]
                        head = b"--frame\r\nContent-Type: image/jpeg\r\n"
                        self.wfile.write(
                            head + b"Content-Length: %d\r\n\r\n" % len(b) + b + b"\r\n"
                        )
                        i += 1
                        time.sleep(pause)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/uav-cam.mjpg"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.server.shutdown()
        self.server.server_close()


def _rows(path):
    lines = path.read_text().splitlines()
    assert all(len(line.split(",")) == 10 for line in lines)  # every line complete
    return np.array([[float(v) for v in line.split(",")] for line in lines]).reshape(-1, 10)


def test_live_sources_are_told_from_paths(tmp_path):
    assert is_live_source("0") and is_live_source("rtsp://cam.local/live")
    assert is_live_source("http://127.0.0.1:8000/a.mjpg") and not is_live_source(tmp_path)
    assert not is_live_source("video.mp4") and not is_live_source("file:///x.mp4")
    assert live_name("2") == "camera2" and live_name("rtsp://10.0.0.5:554/live/main") == "main"
    assert live_name("rtsp://drone.local") == "drone.local"


def test_a_stream_is_tracked_as_it_arrives(jpegs, peaked_onnx, tmp_path, capsys):
    """Every frame the stream sends is counted; frames the network had no time for are
    dropped and reported; rows carry the stream's frame numbers."""
    with _Stream(jpegs) as stream:
        code = main(
            ["track", "--onnx", str(peaked_onnx), "--source", stream.url]
            + ["--out", str(tmp_path), "--no-progress"]
        )
    assert code == 0
    err = capsys.readouterr().err
    (report,) = [line for line in err.splitlines() if "stream ended" in line]
    received, tracked, dropped = (
        int(report.split(word)[0].split()[-1])
        for word in (" frames received", " tracked", " dropped")
    )
    assert received == len(jpegs) and tracked + dropped == received and tracked > 0
    rows = _rows(tmp_path / "uav-cam.txt")
    frames = np.unique(rows[:, 0]).astype(int)
    assert len(rows) and frames.min() >= 1 and frames.max() <= received
    assert len(frames) <= tracked and (np.diff(rows[:, 0]) >= 0).all()


def test_ctrl_c_keeps_what_was_tracked(jpegs, peaked_onnx, tmp_path):
    with _Stream(jpegs, forever=True, fps=60) as stream:
        env = {**os.environ, "HF_HUB_OFFLINE": "1"}
        cmd = [sys.executable, "-m", "stcmot.cli", "track", "--onnx", str(peaked_onnx)]
        cmd += ["--source", stream.url, "--out", str(tmp_path), "--no-progress"]
        proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True)
        result = tmp_path / "uav-cam.txt"
        deadline = time.time() + 120
        while time.time() < deadline and (
            not result.exists() or result.read_text().count("\n") < 20
        ):
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted:" in err and "Traceback" not in err
    rows = _rows(result)
    assert len(rows) >= 20


def test_what_a_live_run_cannot_do_is_refused_at_once(peaked_onnx, tmp_path, capsys):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        url = f"http://127.0.0.1:{s.getsockname()[1]}/x.mjpg"
    common = ["track", "--onnx", str(peaked_onnx), "--source", url, "--no-progress"]
    for extra, words in (
        ([], "cannot open the stream"),
        (["--workers", "2"], "a live source is one stream"),
        (["--video"], "not for a live source"),
        (["--resume"], "cannot be resumed"),
    ):
        start = time.time()
        assert main([*common, *extra, "--out", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("stcmot: error:") == 1, err
        assert time.time() - start < 15
    assert not (tmp_path / "out").exists()
    assert main(["track", "--source", "rtsp://x/y", "--out", str(tmp_path / "o")]) == 2
    assert "needs a trained model" in capsys.readouterr().err
