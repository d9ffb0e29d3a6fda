"""Recording: writing, reading and recovering bags; runs read from them; reports."""
