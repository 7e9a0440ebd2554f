"""MAVLink delivery: the only package that imports pymavlink or mavsdk.

- ``link``: parse a connection string, connect, heartbeat, signing
- ``mission_protocol``: upload, download, clear (mission, fence, rally)
- ``verify``: compare a read-back with what was sent; reshape per autopilot
- ``mavsdk_backend``: the same upload/download through MAVSDK's mission_raw
- ``signing``: keys and a timestamp that never goes backwards

Importing this package does not import pymavlink; import the submodules.
"""

from __future__ import annotations
