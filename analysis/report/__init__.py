"""Reports rendered from data frames: the benchmark report, the study, power and
pre-registration reports, their figures and the HTML rendering."""
