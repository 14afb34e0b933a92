# refsph: the C11 + pthreads task-based SPH engine (docs/how-it-works.md §6).
#
#   cmake -S reference_c -B build/c && cmake --build build/c -j2 && ctest --test-dir build/c
#
# Targets: refsph_lib (librefsph.so, the engine, for the CLI and the Python binding),
# refsph_static (the same objects, for the tests). REFSPH_SANITIZE = address | thread
# builds everything with AddressSanitizer + UBSan or ThreadSanitizer.
cmake_minimum_required(VERSION 3.18)
project(refsph LANGUAGES C)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(REFSPH_SANITIZE "" CACHE STRING "Sanitizer build: empty, address or thread")
if(NOT DEFINED REFSPH_BUILD_TESTS)
  set(REFSPH_BUILD_TESTS ON)
endif()

find_package(Threads REQUIRED)

set(REFSPH_C_FLAGS -std=c11 -D_POSIX_C_SOURCE=200809L -Wall -Wextra -Werror -pedantic
    -ffp-contract=off)
set(REFSPH_OPT_FLAGS -O3 CACHE STRING
    "Optimisation flags of the engine (the tests' deliberate-bug builds take -O0)")
set(REFSPH_SAN_FLAGS "")
if(REFSPH_SANITIZE STREQUAL "address")
  set(REFSPH_SAN_FLAGS -fsanitize=address,undefined -fno-omit-frame-pointer
      -fno-sanitize-recover=all)
  set(REFSPH_OPT_FLAGS -O1 -g)
elseif(REFSPH_SANITIZE STREQUAL "thread")
  set(REFSPH_SAN_FLAGS -fsanitize=thread)
  set(REFSPH_OPT_FLAGS -O1 -g)
elseif(NOT REFSPH_SANITIZE STREQUAL "")
  message(FATAL_ERROR "REFSPH_SANITIZE must be empty, 'address' or 'thread'")
endif()

set(REFSPH_SOURCES
  src/api_tables.c
  src/cell.c
  src/engine.c
  src/engine_fields.c
  src/engine_maketasks.c
  src/engine_timebins.c
  src/error.c
  src/queue.c
  src/runner.c
  src/runner_density.c
  src/runner_force.c
  src/runner_ghost.c
  src/runner_kick_drift.c
  src/runner_limiter.c
  src/runner_timebins.c
  src/naive.c
  src/scheduler.c
  src/space.c
  src/task.c
  src/threadpool.c
)

if(REFSPH_SANITIZE STREQUAL "thread")
  # The O(N^2) reference sums of the tests (naive.c) run in the calling thread on a
  # private copy of the particles: nothing there for TSan to check, so they are left
  # uninstrumented and optimised, to keep the TSan suite's time on the engine.
  set_source_files_properties(src/naive.c PROPERTIES COMPILE_OPTIONS "-fno-sanitize=thread;-O3")
elseif(REFSPH_SANITIZE STREQUAL "address")
  # Still instrumented, but optimised: the O(N^2) sums are the bulk of the ASan
  # suite's longest test (test_cell) and need inlining (naive_dx) to be quick.
  set_source_files_properties(src/naive.c PROPERTIES COMPILE_OPTIONS "-O3")
endif()

# build_id.c: the SHA-256 of the engine's sources (refsph_build_id()), regenerated
# whenever one of them changes; the Python binding compares it with its own hash.
file(GLOB REFSPH_ID_INPUTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.c
     ${CMAKE_CURRENT_SOURCE_DIR}/src/*.h ${CMAKE_CURRENT_SOURCE_DIR}/include/*.h)
set(REFSPH_ID_FILE ${CMAKE_CURRENT_BINARY_DIR}/build_id.c)
set(REFSPH_ID_TXT ${CMAKE_CURRENT_BINARY_DIR}/refsph_build_id.txt)
add_custom_command(OUTPUT ${REFSPH_ID_FILE} ${REFSPH_ID_TXT}
  COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_CURRENT_SOURCE_DIR} -DOUT=${REFSPH_ID_FILE}
          -DOUT_TXT=${REFSPH_ID_TXT}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/refsph_id.cmake
  DEPENDS ${REFSPH_ID_INPUTS} ${CMAKE_CURRENT_SOURCE_DIR}/cmake/refsph_id.cmake
  COMMENT "refsph build id")
list(APPEND REFSPH_SOURCES ${REFSPH_ID_FILE})

add_library(refsph_obj OBJECT ${REFSPH_SOURCES})
set_target_properties(refsph_obj PROPERTIES POSITION_INDEPENDENT_CODE ON C_EXTENSIONS OFF)
target_compile_options(refsph_obj PRIVATE ${REFSPH_C_FLAGS} ${REFSPH_OPT_FLAGS}
                       ${REFSPH_SAN_FLAGS})
target_include_directories(refsph_obj PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
                           PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)

foreach(kind IN ITEMS lib static)
  if(kind STREQUAL "lib")
    add_library(refsph_${kind} SHARED $<TARGET_OBJECTS:refsph_obj>)
    set_target_properties(refsph_${kind} PROPERTIES OUTPUT_NAME refsph)
  else()
    add_library(refsph_${kind} STATIC $<TARGET_OBJECTS:refsph_obj>)
    set_target_properties(refsph_${kind} PROPERTIES OUTPUT_NAME refsph_static)
  endif()
  target_include_directories(refsph_${kind} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_link_libraries(refsph_${kind} PUBLIC Threads::Threads m)
  target_link_options(refsph_${kind} PUBLIC ${REFSPH_SAN_FLAGS})
endforeach()

if(DEFINED SKBUILD)
  install(TARGETS refsph_lib LIBRARY DESTINATION jaxsph/lib)
  # The id the library was built with, for the binding of an installed wheel.
  install(FILES ${REFSPH_ID_TXT} DESTINATION jaxsph/lib)
endif()

if(REFSPH_BUILD_TESTS)
  enable_testing()
  # Each test is a main() program linked against the static library; tests may
  # include the engine's private headers (src/), except naive_physics, the independent
  # transcription of the equations, which uses the public API only.
  set(REFSPH_TESTS test_threadpool test_queue test_scheduler test_iact test_cell
      test_determinism test_badinput test_conservation naive_physics test_timebins)
  foreach(t IN LISTS REFSPH_TESTS)
    add_executable(${t} tests/${t}.c tests/test_util.c)
    target_compile_options(${t} PRIVATE ${REFSPH_C_FLAGS} ${REFSPH_OPT_FLAGS}
                           ${REFSPH_SAN_FLAGS})
    target_include_directories(${t} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src
                               ${CMAKE_CURRENT_SOURCE_DIR}/tests)
    target_link_libraries(${t} PRIVATE refsph_static)
    if(REFSPH_SANITIZE STREQUAL "thread")
      target_compile_definitions(${t} PRIVATE REFSPH_TEST_TSAN)   # test_util.h
    endif()
    add_test(NAME ${t} COMMAND ${t})
    set_tests_properties(${t} PROPERTIES TIMEOUT 600)
  endforeach()
endif()

# The HDF5 reader/writer, the `refsph` program and its tests (written separately).
include(${CMAKE_CURRENT_SOURCE_DIR}/cmake/refsph_io.cmake OPTIONAL)
