"""Docking onto the shutter's guide rail with a fiducial marker and the IMU (seed ``003_…``).

- :mod:`.markers`: ArUco/AprilTag detection and marker pose (``solvePnP`` IPPE_SQUARE; the seed's
  older single-marker estimate as a comparison), reduced to the plane.
- :mod:`.edges`: the marker's corners refitted from its four edges in linear light.
- :mod:`.exposure`: the camera's exposure metered on the marker, so that its white does not clip.
- :mod:`.calibration`: camera calibration from chessboard or ChArUco images.
- :mod:`.amel`: the seed's AMEL block, an EKF fusing marker yaw with the IMU yaw rate, and the
  homogeneous transforms rebuilt from the fused yaw.
- :mod:`.acb`: the seed's ACB block, reference line, Pure Pursuit goal point and PI control.
- :mod:`.core`: the transport-free docking core; :mod:`.service` its bus shell.
"""
