"""What both ends of the link agree on: MAVLink signing, video framing and camera ids, and the
TOML-to-dataclass loader. Imports no other project package but vision (docs/architecture.md)."""
