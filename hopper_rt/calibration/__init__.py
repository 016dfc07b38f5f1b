"""Calibration of the steady-state lookup and the treadmill speed offset (``hopper-rt
calibrate``; Sec. 4.3.1, Fig. 12, Eq. 20 and Sec. 5.3, Fig. 16).

- :mod:`~hopper_rt.calibration.settle`: when a sequence of hop periods has settled;
- :mod:`~hopper_rt.calibration.fit`: the cubic ``V_c = f_ss(T)`` and the offset line;
- :mod:`~hopper_rt.calibration.procedure`: the measurement, on any driver;
- :mod:`~hopper_rt.calibration.file`: the calibration TOML, written and read;
- :mod:`~hopper_rt.calibration.plot`: Figs. 12 and 16 of a calibration.

The procedure and the plots import MuJoCo and matplotlib on use; this package itself
imports neither.
"""
