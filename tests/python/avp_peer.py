"""A fake Apple Vision Pro: the headset side of the avp_stream protocol (gRPC server,
`handtracking.HandTrackingService/StreamHandUpdates`), built on the `avp_stream` package's own
generated `handtracking_pb2` classes, streaming a scripted operator at 90 Hz.

Frames are what the visionOS app sends: row-major 4x4 matrices in the headset's Y-up world, hand
skeletons of 27 joints relative to the wrist. The geometry here is written independently of
rpl-teleop (numpy, Y up).

Usage: avp_peer.py --port 12345 --script interop|walk
Streams open hands at neutral until a line `go` arrives on stdin (or --go-now), then plays the
script (phases printed as JSON lines on stdout with their start times), then streams open hands
until killed. A client connecting later joins the same timeline.
"""

import argparse
import importlib.util
import json
import math
import os
import sys
import threading
import time
from concurrent import futures

import grpc
import numpy as np


def load_pb2():
    """avp_stream's generated messages, loaded from its package files without importing the
    package itself (its __init__ pulls in the video streaming stack)."""
    spec = importlib.util.find_spec("avp_stream")
    path = os.path.join(os.path.dirname(spec.origin), "grpc_msg", "handtracking_pb2.py")
    s = importlib.util.spec_from_file_location("handtracking_pb2", path)
    mod = importlib.util.module_from_spec(s)
    s.loader.exec_module(mod)
    return mod


pb2 = load_pb2()

# The operator in the headset's Y-up world: -z is forward, y up, x right. Head 1.6 m up.
HEAD = np.eye(4)
HEAD[1, 3] = 1.6
# Neutral wrists: 0.3 m in front, 0.4 m below the eyes, 0.2 m to each side.
NEUTRAL = {"left": np.array([-0.2, 1.2, -0.3]), "right": np.array([0.2, 1.2, -0.3])}
FORWARD, LEFT, UP = np.array([0, 0, -1.0]), np.array([-1.0, 0, 0]), np.array([0, 1.0, 0])


def matrix(m4):
    out = pb2.Matrix4x4()
    for r in range(4):
        for c in range(4):
            setattr(out, f"m{r}{c}", float(m4[r, c]))
    return out


def skeleton(shape):
    """27 joint positions in the wrist frame (fingers along the wrist's -z, as the hand points
    forward): wrist, thumb 1-4, index 5-9, middle 10-14, ring 15-19, little 20-24, forearm 25-26."""
    reach = 0.06 if shape == "fist" else 0.17
    pts = np.zeros((27, 3))
    for f, side in enumerate([0.02, 0.0, -0.02, -0.04]):
        for k in range(5):
            pts[5 + 5 * f + k] = [side, 0.0, -reach * (k + 1) / 5]
    for k in range(1, 5):
        pts[k] = [0.03 + 0.01 * k, 0.0, -0.02 * k]
    if shape == "pinch":
        pts[4] = pts[9] + [0.008, 0.0, 0.0]
    pts[25] = [0.0, 0.0, 0.02]
    pts[26] = [0.0, 0.0, 0.25]
    return pts


def hand(side, offset, shape):
    if shape is None:
        return None
    w = np.eye(4)
    w[:3, 3] = NEUTRAL[side] + offset
    h = pb2.Hand(wristMatrix=matrix(w))
    for p in skeleton(shape):
        j = np.eye(4)
        j[:3, 3] = p
        h.skeleton.jointMatrices.append(matrix(j))
    return h


def update(left, right):
    u = pb2.HandUpdate(Head=matrix(HEAD))
    if left is not None:
        u.left_hand.CopyFrom(left)
    if right is not None:
        u.right_hand.CopyFrom(right)
    return u


def circle(t, radius=0.06, hz=0.5):
    """The right wrist tracing a circle in the operator's forward-up plane."""
    a = 2 * math.pi * hz * t
    return radius * (math.cos(a) - 1) * FORWARD + radius * math.sin(a) * UP


def ramp(t, t0, dur):
    return min(max((t - t0) / dur, 0.0), 1.0)


# Scripts: the phase name and the frame at script time t.
def enable_then_open(t, open_until):
    """Both hands pinch for 0.6 s (the enable gesture), then open at neutral; None after."""
    z = np.zeros(3)
    if t < 0.6:
        return "enable", update(hand("left", z, "pinch"), hand("right", z, "pinch"))
    if t < open_until:
        return "open", update(hand("left", z, "open"), hand("right", z, "open"))
    return None


def interop(t):
    z = np.zeros(3)
    if (start := enable_then_open(t, 1.0)) is not None:
        return start
    drag = 0.1 * ramp(t, 1.0, 0.5) * FORWARD
    if t < 4.0:
        return "walk", update(hand("left", drag, "pinch"), hand("right", circle(t - 1.0), "open"))
    if t < 5.0:
        turn = drag + 0.08 * ramp(t, 4.0, 0.3) * LEFT
        return "turn", update(hand("left", turn, "pinch"), hand("right", circle(t - 1.0), "open"))
    if t < 5.5:
        return "release", update(hand("left", z, "open"), hand("right", circle(t - 1.0), "open"))
    if t < 7.5:
        # The left hand raised (its arm tracks) while the right one is not tracked.
        return "right_lost", update(hand("left", 0.06 * UP, "open"), None)
    if t < 8.5:
        return "fist", update(hand("left", z, "fist"), hand("right", z, "open"))
    return "idle", update(hand("left", z, "open"), hand("right", z, "open"))


def walk(t):
    """20 s in the sim: enable, walk forward with the arms following the hands (both wrists on
    circles), turn left, walk on, stop by releasing, then a fist."""
    z = np.zeros(3)
    left_circle = circle(t, radius=0.02, hz=0.4)
    if (start := enable_then_open(t, 1.5)) is not None:
        return start
    fwd = 0.09 * ramp(t, 1.5, 1.0) * FORWARD
    if t < 8.0:
        return "walk", update(hand("left", fwd + left_circle, "pinch"), hand("right", circle(t), "open"))
    if t < 12.0:
        turn = fwd + 0.07 * ramp(t, 8.0, 0.5) * LEFT
        return "turn", update(hand("left", turn, "pinch"), hand("right", circle(t), "open"))
    if t < 16.0:
        return "walk2", update(hand("left", fwd, "pinch"), hand("right", circle(t), "open"))
    if t < 18.0:
        return "release", update(hand("left", z, "open"), hand("right", z, "open"))
    if t < 19.0:
        return "fist", update(hand("left", z, "fist"), hand("right", z, "open"))
    return "idle", update(hand("left", z, "open"), hand("right", z, "open"))


SCRIPTS = {"interop": interop, "walk": walk}


class Timeline:
    """Script time, shared by every client stream: not started until `go`."""

    def __init__(self, script):
        self.script = script
        self.t0 = None
        self.phase = None
        self.lock = threading.Lock()

    def go(self):
        with self.lock:
            if self.t0 is None:
                self.t0 = time.monotonic()

    def frame(self):
        with self.lock:
            t0 = self.t0
        if t0 is None:
            z = np.zeros(3)
            return update(hand("left", z, "open"), hand("right", z, "open"))
        t = time.monotonic() - t0
        phase, u = self.script(t)
        with self.lock:
            if phase != self.phase:
                self.phase = phase
                print(json.dumps({"phase": phase, "t": round(t, 3), "wall": time.time()}), flush=True)
        return u


def serve(port, timeline, rate=90.0):
    def stream(request, context):
        print(json.dumps({"event": "client", "wall": time.time()}), flush=True)
        next_t = time.monotonic()
        while context.is_active():
            yield timeline.frame()
            next_t += 1.0 / rate
            time.sleep(max(0.0, next_t - time.monotonic()))

    handler = grpc.method_handlers_generic_handler("handtracking.HandTrackingService", {
        "StreamHandUpdates": grpc.unary_stream_rpc_method_handler(
            stream, request_deserializer=pb2.HandUpdate.FromString,
            response_serializer=pb2.HandUpdate.SerializeToString)})
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=4))
    server.add_generic_rpc_handlers((handler,))
    server.add_insecure_port(f"127.0.0.1:{port}")
    server.start()
    return server


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, default=12345)
    ap.add_argument("--script", choices=sorted(SCRIPTS), default="interop")
    ap.add_argument("--go-now", action="store_true")
    args = ap.parse_args()
    timeline = Timeline(SCRIPTS[args.script])
    server = serve(args.port, timeline)
    print(json.dumps({"event": "listening", "port": args.port}), flush=True)
    if args.go_now:
        timeline.go()
    for line in sys.stdin:
        if line.strip() == "go":
            timeline.go()
    server.wait_for_termination()


if __name__ == "__main__":
    main()
