# The libFuzzer harnesses (STAGECTL_FUZZ=ON, Clang; tools/fuzz builds and runs them). One
# program per fuzz_*.cpp; the seed corpus of fuzz_NAME is tests/fuzz/NAME/.
file(GLOB fuzz_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_*.cpp)
foreach(src IN LISTS fuzz_sources)
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE stagectl_shell stagectl_warnings)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endforeach()
