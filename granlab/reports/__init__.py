"""The reports a study gets: the standard report, work-precision (bench) and stress reports, and their figures."""
