"""The video framing both ends agree on (docs/video-framing.md): the ENCAPSULATED_DATA chunk
size and the cameras' identities on the link. `sitl.video_sender` frames images with it,
`gcs.video_receiver` reassembles them.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

ENCAPSULATED_PAYLOAD_BYTES = 253
"""Bytes of image data in one ENCAPSULATED_DATA message (the field's fixed length)."""

MAX_PACKETS_PER_IMAGE = 65_535
"""seqnr and DATA_TRANSMISSION_HANDSHAKE.packets are uint16."""


def check_quality(quality: int) -> None:
    """ValueError unless `quality` is a JPEG quality, 1..100."""
    if not (1 <= quality <= 100):
        raise ValueError(f"JPEG quality must be in 1..100, got {quality}")


@dataclass(frozen=True)
class CameraStream:
    """Identity of one onboard camera on the link: its MAVLink component and camera_id."""

    camera_id: int
    component_id: int
    jpeg_quality: int = 75

    def __post_init__(self) -> None:
        if not (0 <= self.camera_id <= 255):
            raise ValueError(f"CameraStream.camera_id must fit a uint8, got {self.camera_id}")
        if not (1 <= self.component_id <= 255):
            raise ValueError(
                f"CameraStream.component_id must be in 1..255, got {self.component_id}"
            )
        check_quality(self.jpeg_quality)


FRONT_CAMERA = CameraStream(camera_id=1, component_id=mavlink2.MAV_COMP_ID_CAMERA)
"""Forward-looking obstacle camera (seed ch. 3)."""

SIDE_CAMERA = CameraStream(camera_id=2, component_id=mavlink2.MAV_COMP_ID_CAMERA2)
"""Right-wing target-tracking camera (seed ch. 4)."""
