"""rotenv's own small learned models, trained on its own upright views (arXiv 2606.22987's finding, offline).

* :mod:`rotenv.learned.data` -- training data from the env (NPZ shards, seeds >= 1,000,000 only);
* ``depth="learned"`` -- a monocular metric-depth U-Net (:mod:`rotenv.learned.depth_net`);
* ``reconstructor="learned"`` -- a single-view reconstructor over the masked points (:mod:`rotenv.learned.recon_net`).
"""
