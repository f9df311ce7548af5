"""Reconstructors: per object, a canonical mesh and a camera-space layout from one view.

The protocols and the result they return are in :mod:`rotenv.recon.base`; registered in
:data:`rotenv.registry.RECONSTRUCTORS`:

* ``geometric`` (:mod:`~rotenv.recon.geometric`) -- a baseline from the masked point map alone;
* ``learned`` (:mod:`~rotenv.recon.learned`) -- rotenv's reconstructor network (:mod:`rotenv.learned`);
* ``oracle``, ``prior_bias`` (:mod:`~rotenv.recon.reference`) -- the harness's checks (they read the truth);
* ``sam3d`` (:mod:`~rotenv.recon.sam3d`) -- Meta SAM 3D Objects in its own CUDA environment;
* ``http`` (:mod:`~rotenv.recon.http`) -- a reconstructor served by ``rotenv serve reconstructor NAME``.

Pose stages (the second stage of a two-stage pipeline) are in :mod:`rotenv.pose`.
"""
