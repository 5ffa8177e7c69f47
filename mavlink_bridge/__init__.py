"""MAVLink bridge: plan.json → missions and setpoint streams, files, verified upload, start."""
