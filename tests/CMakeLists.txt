find_package(GTest REQUIRED)
include(GoogleTest)

# One test executable per source folder (tests/<folder>/*.cpp mirrors src/<folder>).
set(SPACEQUANT_CLI $<TARGET_FILE:spacequant_cli>)
file(GLOB TEST_FOLDERS LIST_DIRECTORIES true ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(folder ${TEST_FOLDERS})
  get_filename_component(name ${folder} NAME)
  if(IS_DIRECTORY ${folder} AND NOT name STREQUAL "layer_probes")
    file(GLOB test_sources CONFIGURE_DEPENDS ${folder}/*.cpp)
    if(test_sources)
      sq_precompile_torch_only_where_used(${test_sources})
      add_executable(test_${name} ${test_sources})
      target_link_libraries(test_${name} PRIVATE spacequant GTest::gtest GTest::gmock GTest::gtest_main)
      target_include_directories(test_${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
      target_precompile_headers(test_${name} REUSE_FROM sq_torch_pch)
      add_dependencies(test_${name} spacequant_cli)  # CLI end-to-end tests run the binary
      target_compile_definitions(test_${name} PRIVATE
        SPACEQUANT_CLI_PATH="$<TARGET_FILE:spacequant_cli>"
        SPACEQUANT_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
        SPACEQUANT_PYTHON="/usr/bin/python3"
        SPACEQUANT_ALLOCATOR_NAME="${SPACEQUANT_ALLOCATOR_ACTIVE}")
      # GOMP_SPINCOUNT as the CLI sets it (util/openmp_wait.h): the suite's hundreds of CLI
      # runs then skip the re-execution; tests/util/test_cpus.cpp clears it to test that.
      # OMP_NUM_THREADS=1: every test, in process and through the CLI, runs on one fixed
      # thread unless it passes --threads, so no thread count follows the load of the tests
      # beside it (ctest -j2) and trained numbers are the same whatever else runs; the
      # tests of the thread rules and the governor clear it (env -u, unsetenv).
      gtest_discover_tests(test_${name} DISCOVERY_MODE PRE_TEST
                           PROPERTIES LABELS ${name} TIMEOUT 900
                           ENVIRONMENT "GOMP_SPINCOUNT=10000;OMP_NUM_THREADS=1")
    endif()
  endif()
endforeach()

# The layers the build enforces (cmake/layers.cmake) reject an upward include.
add_test(NAME Architecture.TheBuildRejectsAnUpwardInclude
         COMMAND ${CMAKE_COMMAND} -DCXX=${CMAKE_CXX_COMPILER} -DTREE=${PROJECT_BINARY_DIR}/layers/export_dataflow
                 -DSRC=${PROJECT_SOURCE_DIR}/src -DHERE=${CMAKE_CURRENT_SOURCE_DIR}/layer_probes
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/layer_probes/check.cmake)
set_tests_properties(Architecture.TheBuildRejectsAnUpwardInclude PROPERTIES LABELS util)

# io's torch.save tests compare with PyTorch through the models tests' reference helpers.
target_sources(test_io PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/models/helpers.cpp)

# The replay of the fuzz corpora and findings runs the fuzz targets' own parsers.
if(TARGET test_fuzz)
  target_link_libraries(test_fuzz PRIVATE spacequant_fuzz_parsers)
endif()
