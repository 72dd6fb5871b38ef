# Reconstruction: cameras, captures, silhouettes, hulls, fitting, tracking, synthetic captures.
