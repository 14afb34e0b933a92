# Top-level build used by `pip install .` (scikit-build-core): builds the C engine
# library (and the `refsph` program when HDF5 is found) into the jaxsph package.
cmake_minimum_required(VERSION 3.18)
project(jaxsph LANGUAGES C)

option(REFSPH_BUILD_TESTS "Build the C engine's CTest programs" ON)
add_subdirectory(reference_c)

if(DEFINED SKBUILD)
  # The gate thresholds travel with the package so `jaxsph validate` works from a wheel.
  install(FILES validation/thresholds.toml validation/precision_model.toml DESTINATION jaxsph)
endif()
