# libFuzzer targets, one per parser of outside input (targets.txt; fuzz/parsers.cpp has
# the parsers, shared with the suite's replay in tests/fuzz). Seeds: fuzz/corpus/<name>/;
# findings kept as regressions: fuzz/regressions/<name>/. scripts/fuzz.sh runs them.
file(STRINGS ${CMAKE_CURRENT_SOURCE_DIR}/targets.txt FUZZ_TARGETS)
foreach(name ${FUZZ_TARGETS})
  add_executable(fuzz_${name} fuzz_main.cpp)
  target_compile_definitions(fuzz_${name} PRIVATE SQ_FUZZ_TARGET="${name}")
  target_link_libraries(fuzz_${name} PRIVATE spacequant_fuzz_parsers)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  set_target_properties(fuzz_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/fuzz)
endforeach()
