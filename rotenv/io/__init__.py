"""Reading and writing data on disk in documented formats (BOP scenes, frame folders)."""
