"""Seeing a view's 3D result: the layers of one view (:mod:`.view_scene`), GLB scene files (:mod:`.glb`), a
third-person picture drawn by MuJoCo (:mod:`.third_person`), legends (:mod:`.legend`) and a rerun recording of
a sweep (:mod:`.rerun_log`)."""
