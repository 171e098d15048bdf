"""The exported C symbols of the Monte Carlo kernels and of generated/wind.c, and their lane layout.

Written into the C by derive/emit/batch_kernels.py and looked up by pvtol/engines/batch.py: the one
spelling of each name both sides use.
"""

#: runs per lane group (doubles per vector) and lane groups interleaved per step
WIDTH = 4
GROUPS = 2
LANES = WIDTH * GROUPS

#: exported names of the entry points that draw the wind's uniform numbers in C (numpy's generator, bit for bit):
#: in generated/batch_<tag>.c the seeded kernels (per batch and per run) and their generator alone, in
#: generated/wind.c the generator of a SeedSequence's pool and the wind from it, the uniform numbers of the
#: runs' parameter streams, and the measurement noise's normals (the ziggurat) of a SeedSequence's pool
SEEDED = "pvtol_batch_seeded_{tag}"
LANES_SEEDED = "pvtol_batch_lanes_seeded_{tag}"
UNIFORMS = "pvtol_uniforms_{tag}"
UNIFORMS_RUN = "pvtol_uniforms_run"
UNIFORMS_POOL = "pvtol_uniforms_pool"
WIND_POOL = "pvtol_wind_pool"
STREAM_UNIFORMS = "pvtol_stream_uniforms"
NORMALS_POOL = "pvtol_normals_pool"
WIND_SEED = "pvtol_wind_seed"

#: the Monte Carlo kernel of the sampled-data loop (generated/batch_<tag>_sampled.c): the per-run kernel with the
#: wind and the measurement noise drawn in C and the schedule made there, and the name of its math build
SAMPLED_KERNEL = "pvtol_batch_sampled_{tag}"
SAMPLED_MATH = "pvtol_math_{tag}_sampled"
