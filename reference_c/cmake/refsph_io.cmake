# HDF5 input/output and the `refsph` program.
#
# Included (OPTIONAL) at the end of reference_c/CMakeLists.txt, after the engine
# target `refsph_lib` is defined. Needs the HDF5 C library; without it this file
# prints a message and builds nothing, so that the Python package still builds.
#
# Targets: refsph_io (object library: src/io_*.c), refsph_cli (the program, output
# name `refsph`), and the CTest programs test_io and fuzz_io
# (when REFSPH_BUILD_TESTS is ON or undefined).

find_package(HDF5 COMPONENTS C)
if(NOT HDF5_FOUND)
  message(STATUS "refsph: HDF5 C library not found: not building the refsph program, "
                 "test_io or fuzz_io (install libhdf5-dev or set HDF5_ROOT)")
  return()
endif()

set(_refsph_dir "${CMAKE_CURRENT_LIST_DIR}/..")
if(HDF5_C_INCLUDE_DIRS)
  set(_refsph_hdf5_inc ${HDF5_C_INCLUDE_DIRS})
else()
  set(_refsph_hdf5_inc ${HDF5_INCLUDE_DIRS})
endif()
if(HDF5_C_LIBRARIES)
  set(_refsph_hdf5_lib ${HDF5_C_LIBRARIES})
else()
  set(_refsph_hdf5_lib ${HDF5_LIBRARIES})
endif()
message(STATUS "refsph: HDF5 ${HDF5_VERSION} found: building refsph, test_io, fuzz_io")

# The engine's flags (REFSPH_C_FLAGS, REFSPH_OPT_FLAGS, REFSPH_SAN_FLAGS from
# CMakeLists.txt, so that REFSPH_SANITIZE builds these targets too), else the house flags.
if(NOT DEFINED REFSPH_C_FLAGS)
  set(REFSPH_C_FLAGS -std=c11 -D_POSIX_C_SOURCE=200809L -Wall -Wextra -Werror -pedantic
      -ffp-contract=off)
  set(REFSPH_OPT_FLAGS -O3)
  set(REFSPH_SAN_FLAGS "")
endif()
function(_refsph_io_flags target)
  set_target_properties(${target} PROPERTIES C_EXTENSIONS OFF)
  target_compile_options(${target} PRIVATE ${REFSPH_C_FLAGS} ${REFSPH_OPT_FLAGS}
                         ${REFSPH_SAN_FLAGS})
  get_target_property(_type ${target} TYPE)
  if(NOT _type STREQUAL "OBJECT_LIBRARY")
    target_link_options(${target} PRIVATE ${REFSPH_SAN_FLAGS})
  endif()
endfunction()

add_library(refsph_io OBJECT "${_refsph_dir}/src/io_fields.c" "${_refsph_dir}/src/io_common.c"
            "${_refsph_dir}/src/io_read.c" "${_refsph_dir}/src/io_write.c")
_refsph_io_flags(refsph_io)
target_include_directories(refsph_io PUBLIC "${_refsph_dir}/include" "${_refsph_dir}/src")
# SYSTEM: warnings inside HDF5's headers are not ours to fix under -Werror.
target_include_directories(refsph_io SYSTEM PUBLIC ${_refsph_hdf5_inc})
target_compile_definitions(refsph_io PUBLIC ${HDF5_C_DEFINITIONS} ${HDF5_DEFINITIONS})
target_link_libraries(refsph_io PUBLIC ${_refsph_hdf5_lib} m)

if(TARGET refsph_lib)
  add_executable(refsph_cli "${_refsph_dir}/src/main.c" "${_refsph_dir}/src/refsph_options.c"
                 "${_refsph_dir}/src/refsph_ics.c" "${_refsph_dir}/src/outdir.c")
  _refsph_io_flags(refsph_cli)
  set_target_properties(refsph_cli PROPERTIES OUTPUT_NAME refsph)
  target_link_libraries(refsph_cli PRIVATE refsph_io refsph_lib)
  if(DEFINED SKBUILD)
    # The wheel holds jaxsph/bin/refsph and, if the engine is shared, jaxsph/lib.
    set_target_properties(refsph_cli PROPERTIES INSTALL_RPATH "$ORIGIN/../lib")
    install(TARGETS refsph_cli RUNTIME DESTINATION jaxsph/bin)
  endif()
else()
  message(STATUS "refsph: engine target refsph_lib not defined: not building the refsph program")
endif()

if(NOT DEFINED REFSPH_BUILD_TESTS OR REFSPH_BUILD_TESTS)
  enable_testing()
  foreach(_t test_io fuzz_io)
    add_executable(${_t} "${_refsph_dir}/tests/${_t}.c")
    _refsph_io_flags(${_t})
    target_link_libraries(${_t} PRIVATE refsph_io)
    add_test(NAME ${_t} COMMAND ${_t})
  endforeach()
  set_tests_properties(fuzz_io PROPERTIES TIMEOUT 120)
  if(REFSPH_SANITIZE STREQUAL "thread")
    # The reader is single-threaded: TSan has nothing to check there, so it only
    # runs a few inputs per class (ASan and the plain build run the default 120).
    set_tests_properties(fuzz_io PROPERTIES ENVIRONMENT "FUZZ_IO_ITERS=10")
  endif()
endif()
