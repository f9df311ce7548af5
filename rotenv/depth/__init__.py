"""Point-map sources: ``source(observation, rng) -> PointMap``, every one in this package.

A point-map source sees the view's :class:`~rotenv.observation.Observation` (RGB, masks, intrinsics, and a
depth channel only where the camera measured one itself) and a per-view ``numpy.random.Generator`` (seeded per
episode and view, so noise is reproducible), and returns a :class:`~rotenv.observation.PointMap`:
camera-frame points per pixel, a valid mask, the intrinsics it back-projected with and whether it is metric
(protocol: :class:`rotenv.depth.base.PointMapSource`). Registered in :data:`rotenv.registry.DEPTH_SOURCES`:

* ``gt`` (:mod:`~rotenv.depth.truth`) -- the true depth as is (in simulation the rendered planar depth);
* ``sensor`` (:mod:`~rotenv.depth.sensor`) -- a D435-like noise model on the true depth;
* ``learned`` (:mod:`~rotenv.depth.learned`) -- rotenv's monocular network (:mod:`rotenv.learned`);
* ``hf``, ``moge``, ``da3`` (:mod:`~rotenv.depth.hf`, :mod:`~rotenv.depth.moge`, :mod:`~rotenv.depth.da3`) --
  adapters of external monocular models (shared helpers: :mod:`~rotenv.depth.adapter`, alignment of a
  relative prediction to the true depth: :mod:`~rotenv.depth.align`);
* ``http`` (:mod:`~rotenv.depth.http`) -- a source served by ``rotenv serve depth NAME``.

``gt`` and ``sensor`` start from the true depth, so they declare ``uses_privileged = True`` and read
``privileged.depth_gt_m``; ``gt`` also declares ``is_ground_truth = True`` (its point map is the truth, so the
MDE-side metrics are off by default). A monocular model implements the same call from ``observation.rgb``
(and ``observation.K`` or its own intrinsics) and, not declaring it, is never given the true depth.
"""
