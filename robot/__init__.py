"""cadloc.robot: mobile-robot localization in the cell.

Differential-drive kinematics and odometry, IMU attitude (the `ahrs` library's Madgwick filter) and
stationarity, fixes from markers (and ArUco images), LiDAR scans against a grid map, the single-receiver
RF method, all fused by a planar EKF (`localizer.Localizer` over contract measurements). Metres, radians.
"""
