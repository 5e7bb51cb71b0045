"""The MAVLink ground-station link: connection, telemetry fusion, commands (pymavlink)."""
