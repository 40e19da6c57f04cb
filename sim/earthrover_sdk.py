"""A stand-in for the Frodobots SDK server of an EarthRover Mini Plus, backed by the sim.

LeRobot's `EarthRoverMiniPlus` robot talks HTTP to the SDK (`hypercorn main:app` on the
robot's laptop). This server answers the same endpoints from the embedded MuJoCo world, so
LeRobot's own client can drive the simulated robot through ving without hardware:

    GET  /data       telemetry: speed, battery, orientation (compass degrees, clockwise),
                     GPS, signal, sensor arrays (accels, gyros, mags, rpms; each entry
                     [values..., timestamp])
    GET  /v2/front   {"front_frame": base64 JPEG, "timestamp"}; /v2/rear likewise
    POST /control    {"command": {"linear": -1..1, "angular": -1..1, "lamp": 0|1}}

The robot runs in real time on its own thread (the world, its GL context and the physics
belong to that thread): a command holds until the next one and expires after
`command_timeout_s`, as the rover's firmware stops a robot that hears nothing. A camera adds
sensor noise of one grey level, as a real one does. For tests: `drop()` stops answering (a
lost link), `freeze_camera()` keeps serving one old frame, `restore()` undoes both.
"""

from __future__ import annotations

import base64
import json
import math
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np

WHEEL_DIAMETER = 0.1  # m, the Mini Plus's wheels
TRACK = 0.2  # m between left and right wheels


class EarthRoverSDK:
    def __init__(
        self,
        place: str,
        seed: int,
        config,
        port: int = 0,
        pose=None,
        episode_seed: int = 0,
        command_timeout_s: float = 0.6,
    ):
        self.place, self.seed, self.config = place, seed, config
        self.pose, self.episode_seed = pose, episode_seed
        self.command_timeout_s = command_timeout_s
        self.rate = config.sim.robot.control_hz
        self.vmax, self.wmax = config.sim.robot.max_linear, config.sim.robot.max_angular
        self._lock = threading.Lock()
        self._cmd = (0.0, 0.0, -math.inf)  # linear, angular in [-1, 1], monotonic time
        self._frame_b64 = ""
        self._telemetry: dict = {}
        self.commands = 0  # /control requests answered
        self.moving = False  # the last physics step had a non-zero command
        self.true_pose = np.zeros(3)
        self.dropped = False
        self.frozen = False
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.httpd = ThreadingHTTPServer(("127.0.0.1", port), self._handler())
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self._threads = [
            threading.Thread(target=self._physics, daemon=True, name="earthrover-physics"),
            threading.Thread(target=self.httpd.serve_forever, daemon=True, name="earthrover-http"),
        ]

    # lifecycle ---------------------------------------------------------------------------
    def start(self) -> EarthRoverSDK:
        for t in self._threads:
            t.start()
        if not self._ready.wait(60.0) or self._error is not None:
            raise RuntimeError(f"the simulated EarthRover did not start: {self._error}")
        return self

    def close(self) -> None:
        self._stop.set()
        self.httpd.shutdown()
        self.httpd.server_close()
        for t in self._threads:
            t.join(timeout=5.0)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    def drop(self) -> None:
        self.dropped = True

    def freeze_camera(self) -> None:
        self.frozen = True

    def restore(self) -> None:
        self.dropped = self.frozen = False

    # the robot ---------------------------------------------------------------------------
    def _physics(self) -> None:
        from sim.places import load_place_config
        from sim.world import SimWorld

        try:
            world = SimWorld(
                self.place,
                self.seed,
                self.config.sim,
                load_place_config(self.place, self.config.place),
            )
            obs = world.reset(np.random.default_rng(self.episode_seed), pose=self.pose)
            self.world = world
        except BaseException as e:  # reported by start()
            self._error = e
            self._ready.set()
            return
        rng = np.random.default_rng(self.episode_seed + 1)
        last_odo, last_t = obs.odometry.copy(), time.monotonic()
        self._publish(obs, 0.0, 0.0, rng)
        self._ready.set()
        period = 1.0 / self.rate
        next_t = time.monotonic()
        try:
            while not self._stop.is_set():
                next_t += period
                with self._lock:
                    lin, ang, at = self._cmd
                if time.monotonic() - at > self.command_timeout_s:
                    lin = ang = 0.0  # the firmware's own watchdog
                self.moving = abs(lin) > 1e-6 or abs(ang) > 1e-6
                obs = world.step(lin * self.vmax, ang * self.wmax)
                now = time.monotonic()
                dt = max(now - last_t, 1e-3)
                d = obs.odometry - last_odo
                forward = d[0] * math.cos(last_odo[2]) + d[1] * math.sin(last_odo[2])
                w = math.remainder(d[2], 2 * math.pi) / dt
                last_odo, last_t = obs.odometry.copy(), now
                self._publish(obs, forward / dt, w, rng)
                time.sleep(max(0.0, next_t - time.monotonic()))
        finally:
            world.close()

    def _publish(self, obs, v: float, w: float, rng) -> None:
        noisy = np.clip(obs.image.astype(np.int16) + rng.integers(-1, 2, obs.image.shape), 0, 255)
        ok, jpg = cv2.imencode(
            ".jpg",
            cv2.cvtColor(noisy.astype(np.uint8), cv2.COLOR_RGB2BGR),
            [cv2.IMWRITE_JPEG_QUALITY, 90],
        )
        ts = time.time()
        to_rpm = 60.0 / (math.pi * WHEEL_DIAMETER)
        left, right = (v - w * TRACK / 2) * to_rpm, (v + w * TRACK / 2) * to_rpm
        theta = float(obs.odometry[2])
        telemetry = {
            "speed": round(abs(v), 4),
            "battery": 87,
            "orientation": round(math.degrees(-theta) % 360.0, 3),  # a compass: clockwise
            "latitude": 0.0,
            "longitude": 0.0,
            "gps_signal": 0,
            "signal_level": 5,
            "vibration": 0.0,
            "lamp": 0,
            "accels": [[0.0, 0.0, 9.81, ts]],
            "gyros": [[0.0, 0.0, w, ts]],
            "mags": [[math.cos(theta), -math.sin(theta), 0.0, ts]],
            "rpms": [[left, right, left, right, ts]],
            "timestamp": ts,
        }
        with self._lock:
            self.true_pose = np.array(self.world.ground_truth().pose())
            if not self.frozen:
                self._frame_b64 = base64.b64encode(jpg.tobytes()).decode() if ok else ""
                self._frame_ts = ts
            self._telemetry = telemetry

    # HTTP --------------------------------------------------------------------------------
    def _handler(self):
        sdk = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # quiet
                pass

            def _reply(self, body: dict) -> None:
                data = json.dumps(body).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def _lost(self) -> bool:
                if sdk.dropped:  # no answer: the client times out as over a dead link
                    time.sleep(2.5)
                    self.close_connection = True
                    return True
                return False

            def do_GET(self):
                if self._lost():
                    return
                with sdk._lock:
                    if self.path == "/data":
                        body = dict(sdk._telemetry)
                    elif self.path in ("/v2/front", "/v2/rear"):
                        key = "front_frame" if self.path.endswith("front") else "rear_frame"
                        body = {key: sdk._frame_b64, "timestamp": sdk._frame_ts}
                    else:
                        self.send_error(404)
                        return
                self._reply(body)

            def do_POST(self):
                if self._lost():
                    return
                if self.path != "/control":
                    self.send_error(404)
                    return
                n = int(self.headers.get("Content-Length", 0))
                try:
                    cmd = json.loads(self.rfile.read(n))["command"]
                    lin = float(np.clip(cmd.get("linear", 0.0), -1, 1))
                    ang = float(np.clip(cmd.get("angular", 0.0), -1, 1))
                except (ValueError, KeyError, TypeError):
                    self.send_error(400)
                    return
                with sdk._lock:
                    sdk._cmd = (lin, ang, time.monotonic())
                    sdk.commands += 1
                self._reply({"message": "Command sent successfully"})

        return Handler
