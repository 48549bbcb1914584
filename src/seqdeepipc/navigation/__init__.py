"""The navigation core shared by training and the onboard runtime (numpy + torch only): geodesy and
GNSS route geometry, the PID + blending controller, the coordinate frames."""
