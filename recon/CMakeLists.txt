# Reconstruction: cameras, captures, silhouettes, hulls, fitting, tracking, synthetic captures.
# One library; sources listed per sub-folder.
