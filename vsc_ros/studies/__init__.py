"""Batches of simulations: parameter sweeps and Monte Carlo studies over the plant's uncertainty, on Dask.

``engine`` (batches of plants advanced together, run on a Dask cluster or in-process), ``sweep``,
``montecarlo`` and its figures. The same scenario code as one run (:mod:`vsc_ros.scenarios`). Imports
:mod:`vsc_ros.core`, :mod:`vsc_ros.scenarios` and :mod:`vsc_ros.analysis`; no rclpy.
"""
