"""Byte layout of the ahrs9 replay files exchanged between CPython and MicroPython (little-endian).

Input: ``<i`` number of cases, then per case ``CASE_HEAD`` (model, number of
steps, 13 parameters), ``x0`` (9 doubles), ``P0`` (81 doubles), then one
``STEP`` record per step.  Parameters: faithful ``(declination, R_ew, R_ns,
gravity, q_diag[9])``; corrected ``(declination, lat0, lon0, h0, q_vel_psd,
q_bias_psd, 0 ...)``.  A step is ``(kind, 19 doubles)``: predict ``(ax, ay,
az, roll, pitch, yaw, dt, 0 ...)``; update ``(m, idx[6], y[6], r_var[6])``, a GNSS fix for
``ahrs9.gnss_measurement``: ``idx`` the measured rows of ``H = [I6 | 0]`` (0, 1, 2, then the
measured velocity components 3..5, in order), ``y[0:3]`` the fix position as the kernel takes it
(latitude and longitude [rad], height [m]; the corrected model converts it to its offset about the
case's origin), then the measured velocities, ``r_var`` the variance of each row.

Output: per step ``<i`` status, then x (9 doubles) and P (81 doubles) after the step.
"""

MODEL_FAITHFUL = 0
MODEL_CORRECTED = 1
KIND_PREDICT = 0
KIND_UPDATE = 1
CASE_HEAD = "<ii13d"
STEP = "<i19d"
OUT_STEP = "<i90d"
