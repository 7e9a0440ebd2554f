"""MAVLink delivery: the only package that imports pymavlink or mavsdk.

- ``session``: ``connect(url, backend=)`` for either backend, and ``deliver``
  (upload, read back, verify, say what the vehicle holds after a failure)
- ``dialect``: pymavlink's generated dialect (every MAVLink number), MAVLink 2 chosen once
- ``messages``: one typed sender per message we send
- ``link``: parse a connection string, connect, heartbeat, signing
- ``mission_protocol``: upload, download, clear (mission, fence, rally)
- ``verify``: compare a read-back with what was sent, by the autopilot's read-back rules
- ``control``: telemetry, modes, arming, takeoff; ``offboard``: fly a trajectory
- ``mavsdk_backend``, ``mavsdk_offboard``: the same through MAVSDK
- ``signing``: keys and a timestamp that never goes backwards

Importing this package does not import pymavlink; import the submodules.
"""

from __future__ import annotations
