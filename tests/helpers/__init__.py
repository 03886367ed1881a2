"""What several test modules share. No test module imports another test module; they import from here.

- :mod:`tests.helpers.rows`: CSV-like rows (``Row``) and the plain-loop ``raw_from_rows`` (the
  RawScene contract restated), tracks at city-like magnitudes, random rows.
- :mod:`tests.helpers.maps`: map stand-ins: ``ToyMap`` (a CityMap-like lane table), ``lane``,
  ``random_map``; ``NoLanes`` (no lanes, drivable area by a threshold).
- :mod:`tests.helpers.scenes`: ``framed_scenes`` (random rows framed by ``build_scene`` on a random
  toy map) and ``assert_same_scene`` (field-by-field, bit-exact).
- :mod:`tests.helpers.zoo`: ``small(name)``, a zoo model at test size (``SMALL``, ``SMALL_DIFF``).
- :mod:`tests.helpers.train`: a tiny two-stage model, a fake zoo that knows it, an in-memory loader.
- :mod:`tests.helpers.ddp_worker`: the torchrun worker of tests/test_ddp.py (run with ``-m``).
- :mod:`tests.helpers.cli`: run the installed ``admbench`` entry point in a subprocess.

Fixtures (``real_root``, ``real_maps``, ``one_torch_thread``) live in tests/conftest.py.
"""
