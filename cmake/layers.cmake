# One static library per layer of the library (src/layers.txt: a folder of src/ and the
# folders directly below it). A layer's include path is a tree of links under
# <build>/layers/<name>/ that holds its own folder and every folder below it, nothing
# else: `#include "study/..."` from export/ finds no such file. The layer links the
# libraries directly below it, so the link order follows the same arrows.

# sq_layer_name(<folder> <var>): export/ir -> export_ir.
function(sq_layer_name folder var)
  string(REPLACE "/" "_" name ${folder})
  set(${var} ${name} PARENT_SCOPE)
endfunction()

# The include tree of a layer that reaches the folders REACH.
function(sq_layer_tree tree)
  set(reach ${ARGN})
  file(REMOVE_RECURSE ${tree})
  file(MAKE_DIRECTORY ${tree})
  foreach(folder ${reach})
    # A sub-folder whose parent is reached whole travels with it.
    get_filename_component(parent ${folder} DIRECTORY)
    if(parent AND parent IN_LIST reach)
      continue()
    endif()
    if(parent)
      file(MAKE_DIRECTORY ${tree}/${parent})
    endif()
    file(CREATE_LINK ${PROJECT_SOURCE_DIR}/src/${folder} ${tree}/${folder} SYMBOLIC)
  endforeach()
endfunction()

# sq_layer(<folder> <below>...): the library sq_<name> of src/<folder>/*.cpp (plus
# SQ_EXTRA_SOURCES_<folder>, generated sources).
function(sq_layer folder)
  sq_layer_name(${folder} name)
  set(below ${ARGN})
  file(GLOB sources CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/${folder}/*.cpp)
  if(NOT sources)
    message(FATAL_ERROR "src/layers.txt: src/${folder} has no .cpp files")
  endif()
  sq_precompile_torch_only_where_used(${sources})
  add_library(sq_${name} STATIC ${sources} ${SQ_EXTRA_SOURCES_${folder}})
  set(reach ${folder})
  foreach(b ${below})
    sq_layer_name(${b} bname)
    if(NOT TARGET sq_${bname})
      message(FATAL_ERROR "src/layers.txt: '${folder}' is above '${b}', which is not a layer listed before it")
    endif()
    target_link_libraries(sq_${name} PUBLIC sq_${bname})
    get_property(breach GLOBAL PROPERTY SQ_REACH_${bname})
    list(APPEND reach ${breach})
  endforeach()
  list(REMOVE_DUPLICATES reach)
  set_property(GLOBAL PROPERTY SQ_REACH_${name} ${reach})
  sq_layer_tree(${PROJECT_BINARY_DIR}/layers/${name} ${reach})
  target_include_directories(sq_${name} PRIVATE ${PROJECT_BINARY_DIR}/layers/${name})
  target_link_libraries(sq_${name} PUBLIC sq_deps)
  target_precompile_headers(sq_${name} REUSE_FROM sq_torch_pch)
endfunction()

# Every layer of FILE; SQ_TOP_LAYERS (in the caller): the libraries of all of them.
function(sq_layers_from file)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${file})
  file(STRINGS ${file} lines REGEX "^[a-z]")
  set(targets "")
  foreach(line ${lines})
    string(REGEX REPLACE "[ \t]+" ";" words "${line}")
    sq_layer(${words})
    list(GET words 0 folder)
    sq_layer_name(${folder} name)
    list(APPEND targets sq_${name})
  endforeach()
  set(SQ_TOP_LAYERS ${targets} PARENT_SCOPE)
endfunction()
