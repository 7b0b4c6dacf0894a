# The precompiled <torch/torch.h> (570 MB) costs a translation unit that never uses
# libtorch ~4 s to load and makes its own code compile ~2.5x slower (every name lookup
# searches libtorch's declarations): export/rtl/codegen.cpp takes 16 s with it and 6 s
# without. Only sources that include libtorch, directly or through the project's own
# headers, get it.

# result: ON when `file` includes <torch/...>, <ATen/...> or <c10/...>, directly or
# through a quoted include found beside it or under src/ or tests/.
function(sq_includes_torch file result)
  get_property(known GLOBAL PROPERTY "SQ_TORCH:${file}" SET)
  if(known)
    get_property(value GLOBAL PROPERTY "SQ_TORCH:${file}")
    set(${result} ${value} PARENT_SCOPE)
    return()
  endif()
  set_property(GLOBAL PROPERTY "SQ_TORCH:${file}" OFF)  # an include cycle ends here
  file(STRINGS ${file} includes REGEX "^[ \t]*#[ \t]*include")
  get_filename_component(dir ${file} DIRECTORY)
  set(value OFF)
  foreach(line IN LISTS includes)
    if(line MATCHES "<(torch|ATen|c10)/")
      set(value ON)
    elseif(line MATCHES "\"([^\"]+)\"")
      foreach(candidate ${dir}/${CMAKE_MATCH_1} ${PROJECT_SOURCE_DIR}/src/${CMAKE_MATCH_1}
                        ${PROJECT_SOURCE_DIR}/tests/${CMAKE_MATCH_1})
        if(EXISTS ${candidate})
          sq_includes_torch(${candidate} header)
          if(header)
            set(value ON)
          endif()
          break()
        endif()
      endforeach()
    endif()
    if(value)
      break()
    endif()
  endforeach()
  set_property(GLOBAL PROPERTY "SQ_TORCH:${file}" ${value})
  set(${result} ${value} PARENT_SCOPE)
endfunction()

# Marks the sources among ARGN that do not include libtorch SKIP_PRECOMPILE_HEADERS (in
# the calling directory, where their targets are defined).
function(sq_precompile_torch_only_where_used)
  foreach(source ${ARGN})
    sq_includes_torch(${source} uses)
    if(NOT uses)
      set_source_files_properties(${source} PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
    endif()
  endforeach()
endfunction()
