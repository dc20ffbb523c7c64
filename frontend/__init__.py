"""Server-rendered pages: annotator pages and the project manager's views."""
