"""rotenv: stress-test single-view 3D reconstruction under robot wrist-camera rotation."""
__version__ = "0.1.0"
