# The build's layers reject an include that runs back up (cmake/layers.cmake): with the
# include path CMake gives the dataflow layer, down.cpp (an include below it) compiles and
# up.cpp (an include of the HLS generator, above it) fails on that include; with the
# whole src/ on the path, up.cpp compiles, so nothing but the layer's path stopped it.
# -DCXX=<compiler> -DTREE=<build>/layers/export_dataflow -DSRC=<source>/src -DHERE=<this folder>
function(probe file include_dir result output)
  execute_process(COMMAND ${CXX} -std=c++17 -fsyntax-only -I${include_dir} ${HERE}/${file}
                  RESULT_VARIABLE rc ERROR_VARIABLE err OUTPUT_QUIET)
  set(${result} ${rc} PARENT_SCOPE)
  set(${output} "${err}" PARENT_SCOPE)
endfunction()
if(NOT IS_DIRECTORY ${TREE})
  message(FATAL_ERROR "no layer tree at ${TREE}")
endif()
probe(down.cpp ${TREE} rc err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "down.cpp did not compile in the dataflow layer:\n${err}")
endif()
probe(up.cpp ${SRC} rc err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "up.cpp did not compile with all of src/:\n${err}")
endif()
probe(up.cpp ${TREE} rc err)
if(rc EQUAL 0)
  message(FATAL_ERROR "up.cpp compiled in the dataflow layer: an include of export/hls passed")
endif()
if(NOT err MATCHES "export/hls/csim.h: No such file or directory")
  message(FATAL_ERROR "up.cpp failed in the dataflow layer, but not on its include:\n${err}")
endif()
message(STATUS "the dataflow layer rejects export/hls/csim.h and accepts export/ir, util")
