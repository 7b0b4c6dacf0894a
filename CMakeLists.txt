cmake_minimum_required(VERSION 3.18)
project(spacequant LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

find_package(Torch REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(nlohmann_json REQUIRED)
find_package(cxxopts REQUIRED)
find_package(Threads REQUIRED)
find_package(ONNX REQUIRED)  # libonnx-dev: the protobuf classes of the QONNX writer

# Checking builds (scripts/test.sh --sanitize, scripts/fuzz.sh): AddressSanitizer and
# UndefinedBehaviorSanitizer over the library, the CLI and the tests; the fuzz targets
# (fuzz/, libFuzzer) need clang. Both replace tcmalloc: ASan brings its own malloc.
option(SPACEQUANT_SANITIZE "Build with -fsanitize=address,undefined" OFF)
option(SPACEQUANT_FUZZ "Build the libFuzzer targets of fuzz/ (clang; implies SPACEQUANT_SANITIZE)" OFF)
if(SPACEQUANT_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "SPACEQUANT_FUZZ needs clang (libFuzzer); configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  set(SPACEQUANT_SANITIZE ON)
  # Coverage feedback for the fuzzers from every parser in the library.
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(SPACEQUANT_SANITIZE)
  # Any UB report fails the run (no recovery), like an ASan report.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g1)
  add_link_options(-fsanitize=address,undefined)
  set(SPACEQUANT_ALLOCATOR system CACHE STRING "" FORCE)
endif()

# A caching allocator for every binary: glibc's malloc hands each large tensor back to
# the OS and the next one page-faults in, which costs libtorch's element-wise ops up to
# 30x here. tcmalloc (libgoogle-perftools-dev) keeps freed pages.
set(SPACEQUANT_ALLOCATOR tcmalloc CACHE STRING "malloc linked into the binaries: tcmalloc or system")
set_property(CACHE SPACEQUANT_ALLOCATOR PROPERTY STRINGS tcmalloc system)
set(ALLOCATOR_LIBS "")
set(SPACEQUANT_ALLOCATOR_ACTIVE "glibc malloc")  # what spacequant --version must report
if(SPACEQUANT_ALLOCATOR STREQUAL "tcmalloc")
  find_library(TCMALLOC_LIBRARY NAMES tcmalloc_minimal tcmalloc)
  if(TCMALLOC_LIBRARY)
    # --no-as-needed: nothing calls tcmalloc by name; it must still be loaded, before libc.
    set(ALLOCATOR_LIBS -Wl,--no-as-needed ${TCMALLOC_LIBRARY})
    set(SPACEQUANT_ALLOCATOR_ACTIVE tcmalloc)
    message(STATUS "spacequant: allocator tcmalloc (${TCMALLOC_LIBRARY})")
  else()
    message(WARNING "spacequant: tcmalloc not found (install libgoogle-perftools-dev); using glibc malloc")
  endif()
elseif(NOT SPACEQUANT_ALLOCATOR STREQUAL "system")
  message(FATAL_ERROR "SPACEQUANT_ALLOCATOR='${SPACEQUANT_ALLOCATOR}': allowed: tcmalloc, system")
endif()

# What every layer compiles and links with: the outside libraries and the warnings.
add_library(sq_deps INTERFACE)
target_link_libraries(sq_deps INTERFACE ${ALLOCATOR_LIBS} ${TORCH_LIBRARIES} ${OpenCV_LIBS} Eigen3::Eigen
                      nlohmann_json::nlohmann_json Threads::Threads onnx_proto ${CMAKE_DL_LIBS})
target_include_directories(sq_deps INTERFACE ${TORCH_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS})
target_compile_options(sq_deps INTERFACE -Wall -Wno-unused-parameter)

# libtorch headers dominate compile time: <torch/torch.h> is precompiled once, here, and
# reused by every target (for the sources that include libtorch:
# cmake/precompiled_torch.cmake).
# (file(CONFIGURE) writes it only when its content changes: no rebuild on every configure.)
file(CONFIGURE OUTPUT ${PROJECT_BINARY_DIR}/generated/torch_pch.cpp CONTENT "// owns the precompiled <torch/torch.h>\n")
add_library(sq_torch_pch STATIC ${PROJECT_BINARY_DIR}/generated/torch_pch.cpp)
target_link_libraries(sq_torch_pch PUBLIC sq_deps)
target_precompile_headers(sq_torch_pch PRIVATE <torch/torch.h>)

# The static files the FPGA generators write out travel inside the binary
# (cmake/embed_files.cmake): the HLS library, g++ shim and C-simulation driver; the
# Verilog module library and the Verilator test bench.
function(embed_files ROOT FUNCTION HEADER OUT)
  file(GLOB_RECURSE files CONFIGURE_DEPENDS ${ROOT}/*)
  add_custom_command(OUTPUT ${OUT}
                     COMMAND ${CMAKE_COMMAND} -DROOT=${ROOT} -DOUT=${OUT} -DFUNCTION=${FUNCTION} -DHEADER=${HEADER}
                             -P ${PROJECT_SOURCE_DIR}/cmake/embed_files.cmake
                     DEPENDS ${files} ${PROJECT_SOURCE_DIR}/cmake/embed_files.cmake
                     COMMENT "Embedding ${ROOT}")
  set_source_files_properties(${OUT} PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
endfunction()
set(HLS_LIBRARY_CPP ${PROJECT_BINARY_DIR}/generated/hls_library_files.cpp)
set(RTL_LIBRARY_CPP ${PROJECT_BINARY_DIR}/generated/rtl_library_files.cpp)
embed_files(${PROJECT_SOURCE_DIR}/src/export/hls/lib hls_library_files export/hls/codegen.h ${HLS_LIBRARY_CPP})
embed_files(${PROJECT_SOURCE_DIR}/src/export/rtl/files rtl_library_files export/rtl/codegen.h ${RTL_LIBRARY_CPP})
set(SQ_EXTRA_SOURCES_export/hls ${HLS_LIBRARY_CPP})
set(SQ_EXTRA_SOURCES_export/rtl ${RTL_LIBRARY_CPP})
# Kernels whose vectorization depends on floating-point flags (target_clones gives them
# an AVX2 version; a per-function optimize attribute would stop inlining instead):
# the fake quantizers' selects vectorize only without trapping math, and the
# requantizer (the definition of a quantized layer's codes) must not be contracted
# into FMAs.
set_source_files_properties(${PROJECT_SOURCE_DIR}/src/quant/fake_quant.cpp PROPERTIES
                            COMPILE_OPTIONS -fno-trapping-math SKIP_PRECOMPILE_HEADERS ON)
set_source_files_properties(${PROJECT_SOURCE_DIR}/src/quant/requantizer.cpp PROPERTIES
                            COMPILE_OPTIONS -ffp-contract=off SKIP_PRECOMPILE_HEADERS ON)
include(${PROJECT_SOURCE_DIR}/cmake/precompiled_torch.cmake)

# One library per layer of src/layers.txt (cmake/layers.cmake): each sees only its own
# folder and the folders below it, so an include that runs back up the house does not
# compile. `spacequant` is all of them; the CLI and the tests link it.
include(${PROJECT_SOURCE_DIR}/cmake/layers.cmake)
sq_layers_from(${PROJECT_SOURCE_DIR}/src/layers.txt)
add_library(spacequant INTERFACE)
target_link_libraries(spacequant INTERFACE ${SQ_TOP_LAYERS})
target_include_directories(spacequant INTERFACE ${PROJECT_SOURCE_DIR}/src)

file(GLOB CLI_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/tools/*.cpp)
sq_precompile_torch_only_where_used(${CLI_SOURCES})
add_executable(spacequant_cli ${CLI_SOURCES})
set_target_properties(spacequant_cli PROPERTIES OUTPUT_NAME spacequant
                      RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
target_link_libraries(spacequant_cli PRIVATE spacequant cxxopts::cxxopts)
target_precompile_headers(spacequant_cli REUSE_FROM sq_torch_pch)

# The parsers of outside input behind one entry point: the fuzz targets and the suite's
# replay of the fuzz corpora (tests/fuzz) link it.
set(FUZZ_PARSER_SOURCES ${PROJECT_SOURCE_DIR}/fuzz/parsers.cpp ${PROJECT_SOURCE_DIR}/fuzz/fuzz_input.cpp)
sq_precompile_torch_only_where_used(${FUZZ_PARSER_SOURCES})
add_library(spacequant_fuzz_parsers STATIC ${FUZZ_PARSER_SOURCES})
target_include_directories(spacequant_fuzz_parsers PUBLIC ${PROJECT_SOURCE_DIR}/fuzz)
target_link_libraries(spacequant_fuzz_parsers PUBLIC spacequant)
target_precompile_headers(spacequant_fuzz_parsers REUSE_FROM sq_torch_pch)

include(CTest)
if(BUILD_TESTING)
  add_subdirectory(tests)
endif()
if(SPACEQUANT_FUZZ)
  add_subdirectory(fuzz)
endif()
