"""The pipeline stages on synthetic vehicle and camera messages, in process."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.behaviours import IdleBehaviour, create_behaviour
from gcs.codec import MavlinkCodec
from gcs.config_schema import GcsConfig, GcsStepConfig
from gcs.pipeline import Pipeline, PipelineConfig, VisionConfig, row_extremes
from tests.gcs.synthetic_vehicle import SyntheticVehicle, roll_of
from vision.geometry import obstacle_edge_bearings

STEPS = GcsConfig(behaviour="step_response", start_s=1.0,
                  steps=[GcsStepConfig(hold_s=2.0, roll_deg=60.0)])


def _pipeline(gcs: GcsConfig = STEPS, **kw: Any) -> Pipeline:
    return Pipeline(PipelineConfig(**kw), create_behaviour(gcs))


def _fly(pipeline: Pipeline, vehicle: SyntheticVehicle, seconds: float, mode: list[str],
         start_s: float = 0.0, limits: bool = True, rate_hz: float = 50.0) -> list[Any]:
    """Feed telemetry at rate_hz (heartbeat at 1 Hz, mode following the requests)."""
    out: list[Any] = []
    if limits:
        for m in vehicle.limits():
            out += pipeline.on_message(m)
    out += pipeline.on_message(vehicle.vfr_hud())
    out += pipeline.on_message(vehicle.position(start_s))
    n = round(seconds * rate_hz)
    for k in range(n):
        t = start_s + k / rate_hz
        sent = pipeline.on_message(vehicle.attitude(t))
        for s in sent:
            if s.get_type() == "COMMAND_LONG":
                mode[0] = "GUIDED" if int(s.param2) == 15 else "AUTO"
        out += sent
        if k % round(rate_hz / 2) == 0:
            out += pipeline.on_message(vehicle.heartbeat(mode[0]))
    return out


def test_no_command_is_taken_before_the_attitude_limits_are_known() -> None:
    pipeline, vehicle = _pipeline(), SyntheticVehicle()
    out = _fly(pipeline, vehicle, 3.0, ["AUTO"], limits=False)
    assert out == [] and pipeline.stats.setpoints_sent == 0


def test_guided_setpoints_stream_clamped_at_rate_then_auto() -> None:
    pipeline, vehicle = _pipeline(), SyntheticVehicle()
    out = _fly(pipeline, vehicle, 5.0, ["AUTO"])
    kinds = [m.get_type() for m in out]
    modes = [int(m.param2) for m in out if m.get_type() == "COMMAND_LONG"]
    assert modes == [15, 10]  # GUIDED, then AUTO after the sequence
    setpoints = [m for m in out if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert kinds.index("COMMAND_LONG") < kinds.index("SET_ATTITUDE_TARGET")
    assert all(roll_of(m) == pytest.approx(math.radians(40.0), abs=1e-6) for m in setpoints)
    assert pipeline.setpoint_rate_hz() == pytest.approx(25.0, rel=0.02)
    assert [e["kind"] for e in pipeline.mode_events()] == ["request", "confirmed", "handback",
                                                            "resumed"]


def test_override_by_the_pilot_stops_the_setpoints() -> None:
    pipeline, vehicle = _pipeline(), SyntheticVehicle()
    mode = ["AUTO"]
    _fly(pipeline, vehicle, 1.6, mode)
    assert pipeline.modes.in_command
    pipeline.on_message(vehicle.heartbeat("MANUAL"))
    out = []
    for k in range(50):
        out += pipeline.on_message(vehicle.attitude(1.6 + k * 0.02))
    assert out == []
    assert pipeline.mode_events()[-1]["kind"] == "override"
    assert pipeline.behaviour.report()["ended_by"] == "override"


def test_frame_bearing_matches_the_pixel_geometry_and_is_fused() -> None:
    pipeline = Pipeline(PipelineConfig(vision=VisionConfig(object_radius_m=None)),
                        IdleBehaviour(GcsConfig()))
    vehicle = SyntheticVehicle()
    pipeline.on_message(vehicle.vfr_hud())
    pipeline.on_message(vehicle.attitude(0.98))
    column = 400.0
    for m in vehicle.frame(1000, column):
        pipeline.on_message(m)
    pipeline.on_message(vehicle.attitude(1.0))
    assert pipeline.stats.frames_processed == 1 and pipeline.stats.measurements_fused == 1
    spec = pipeline.vision.spec
    expected = math.atan2(column - spec.principal_point_px[0], spec.focal_px)
    estimate = pipeline.estimator.estimate()
    assert estimate is not None
    assert estimate.bearing_rad == pytest.approx(expected, abs=math.atan(1.0 / spec.focal_px))


def test_stale_and_future_frames_are_dropped_and_counted() -> None:
    pipeline = _pipeline(max_frame_age_s=0.5)
    vehicle = SyntheticVehicle()
    pipeline.on_message(vehicle.vfr_hud())
    pipeline.on_message(vehicle.attitude(10.0))
    for m in vehicle.frame(9000, 320.0):  # 1 s old
        pipeline.on_message(m)
    for m in vehicle.frame(12000, 320.0):  # 2 s ahead: another clock
        pipeline.on_message(m)
    for m in vehicle.frame(9800, 320.0):
        pipeline.on_message(m)
    s = pipeline.stats
    assert (s.frames_received, s.frames_stale, s.frames_future, s.frames_processed) == (3, 1, 1, 1)


def test_forged_and_orphan_chunks_are_refused_and_the_next_frame_still_works() -> None:
    pipeline = _pipeline()
    vehicle = SyntheticVehicle()
    pipeline.on_message(vehicle.vfr_hud())
    pipeline.on_message(vehicle.attitude(1.0))
    capture, handshake, *chunks = vehicle.frame(1000, 300.0)
    for m in [capture, handshake, *reversed(chunks)]:  # reordered by the network: still whole
        pipeline.on_message(m)
    assert pipeline.stats.frames_processed == 1
    capture, handshake, *chunks = vehicle.frame(1040, 300.0)
    forged = SyntheticVehicle().frame(1040, 100.0)[5]  # same seqnr, other bytes and seq
    for m in [capture, handshake, *chunks[:5], forged, *chunks[5:]]:
        pipeline.on_message(m)
    rx = pipeline.receiver.stats
    assert rx.chunks_wrong_sequence == 1  # the forgery is refused, the real frame kept
    assert pipeline.stats.frames_processed == 2
    capture, _lost_handshake, *chunks = vehicle.frame(1080, 300.0)
    for m in [capture, *chunks]:
        pipeline.on_message(m)
    assert pipeline.stats.frames_processed == 2
    assert rx.chunks_orphan == len(chunks)
    for m in vehicle.frame(1120, 300.0):
        pipeline.on_message(m)
    assert pipeline.stats.frames_processed == 3


def _wire(messages: list[Any]) -> list[bytes]:
    codec = MavlinkCodec()
    return [codec.encode(m) for m in messages]


def test_the_same_messages_give_the_same_setpoints_byte_for_byte() -> None:
    def run() -> list[Any]:
        pipeline, vehicle = _pipeline(), SyntheticVehicle()
        out = _fly(pipeline, vehicle, 1.5, ["AUTO"])
        for k in range(5):
            for m in vehicle.frame(1500 + 40 * k, 300.0 + 10 * k):
                out += pipeline.on_message(m)
            out += pipeline.on_message(vehicle.attitude(1.52 + 0.04 * k))
        out += _fly(pipeline, vehicle, 2.0, ["GUIDED"], start_s=1.8)
        return out

    a, b = run(), run()
    assert len(a) > 20 and _wire(a) == _wire(b)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), roll=st.floats(-0.8, 0.8), pitch=st.floats(-0.4, 0.4))
def test_row_extremes_give_the_same_edge_bearings_as_every_pixel(seed: int, roll: float,
                                                                 pitch: float) -> None:
    rng = np.random.default_rng(seed)
    mask = np.zeros((120, 160), dtype=np.uint8)
    for _ in range(3):
        u, v = rng.integers(0, 150), rng.integers(0, 110)
        mask[v:v + rng.integers(2, 40), u:u + rng.integers(2, 40)] = 255
    rows, cols = np.nonzero(mask)
    pixels = np.column_stack([cols, rows]).astype(float)
    spec = VisionConfig(width_px=160, height_px=120).spec()
    shuffled = pixels[rng.permutation(len(pixels))]
    exact = obstacle_edge_bearings(spec, pixels, roll, pitch)
    assert obstacle_edge_bearings(spec, row_extremes(pixels), roll, pitch) == exact
    assert obstacle_edge_bearings(spec, row_extremes(shuffled), roll, pitch) == exact


def test_vision_stage_undistorts_with_the_configured_lens_calibration(tmp_path: Any) -> None:
    """The same distorted SITL frame: with [vision] calibration_file its bearing is the true
    centre bearing of the post; without, it is off by pixels."""
    import dataclasses

    import cv2

    from gcs.pipeline import VisionStage
    from gcs.video_receiver import CapturePosition, ReceivedFrame
    from sitl.render import CameraRenderer
    from sitl.world import Cylinder, World
    from vision.calibration import CameraCalibration, distortion_maps, save_calibration

    vision = VisionConfig(width_px=320, height_px=240, hfov_deg=70.0)
    spec = vision.spec()
    lens = CameraCalibration(spec.intrinsics(), np.array([-0.3, 0.1, 0.0, 0.0, 0.0]), 320, 240)
    path = tmp_path / "lens.yaml"
    save_calibration(path, lens)
    cyl = Cylinder(60.0, -20.0, 3.0, 80.0)
    image = CameraRenderer(World(obstacles=(cyl,)), spec).render(
        np.array([0.0, 0.0, -40.0]), 0.0, 0.0, 0.0, with_mask=False).image_bgr
    seen = cv2.remap(image, *distortion_maps(lens, spec), cv2.INTER_LINEAR)
    frame = ReceivedFrame(1, 100, 1, 0, 1000, CapturePosition(0.0, 0.0, 40.0, 40.0),
                          np.array([1.0, 0.0, 0.0, 0.0]), seen, b"", 0.0)
    truth = math.atan2(cyl.east_m, cyl.north_m)
    pixel = spec.hfov_rad / spec.width_px
    corrected = VisionStage(dataclasses.replace(vision, calibration_file=str(path)))
    raw = VisionStage(vision)
    m_corrected, m_raw = corrected.process(frame), raw.process(frame)
    assert m_corrected is not None and m_raw is not None
    assert m_corrected.bearing_rad == pytest.approx(truth, abs=pixel)
    assert abs(m_raw.bearing_rad - truth) > 3.0 * pixel
    with pytest.raises(ValueError, match="calibration file not found"):
        VisionConfig(calibration_file=str(tmp_path / "missing.yaml"))


def test_pipeline_tells_a_diving_behaviour_the_altitude_floor_it_keeps() -> None:
    from gcs.safety_floor import SafetyConfig

    behaviour = create_behaviour(GcsConfig(behaviour="avoid_3d"))
    Pipeline(PipelineConfig(safety=SafetyConfig(min_altitude_m=22.0, lookahead_s=3.5)),
             behaviour)
    assert (behaviour.floor_m, behaviour.floor_lookahead_s) == (22.0, 3.5)  # type: ignore[attr-defined]
