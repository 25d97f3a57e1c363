find_package(GTest REQUIRED)
include(GoogleTest)

# tests/support: the allocation guard of the no-allocation tests. Linked into every test program;
# being a static library, it enters (and replaces the allocation functions of) only the programs
# that use it.
add_library(stagectl_test_support STATIC ${CMAKE_CURRENT_SOURCE_DIR}/support/alloc_guard.cpp)
target_include_directories(stagectl_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(stagectl_test_support PRIVATE stagectl_warnings)

# One test program per file. tests/core/* link the pure core alone; tests/shell/* link the
# Linux shell. Tests find the repository's config files through STAGECTL_SOURCE_DIR.
function(stagectl_add_test_dir dir lib)
  file(GLOB test_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*.cpp)
  foreach(src IN LISTS test_sources)
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE ${lib} stagectl_test_support GTest::gtest GTest::gtest_main
                                          stagectl_warnings)
    target_compile_definitions(${name} PRIVATE STAGECTL_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                                               STAGECTL_BINARY_DIR="${CMAKE_BINARY_DIR}")
    # The clock-drift runs measure a real-time loop on SCHED_OTHER against the wall clock for
    # 20 s each: alone, so that other tests' threads on the same cores are not what they
    # measure, and labelled timing instead of shell, so that the sanitizer stages (labels core
    # and shell) leave them out: there they measure the sanitizer (in CI the ASan build's run
    # counted three times the slips the clock offset explains and ended in drive_not_enabled).
    # The PLL runs under the sanitizers in its unit tests and the timer-clock no-allocation
    # tests. One label only: gtest_discover_tests splits a list-valued property into arguments.
    if(name STREQUAL "test_clock_drift")
      gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 TEST_FILTER "ClockDrift.RxPhase*"
                           PROPERTIES LABELS ${dir})
      gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 TEST_FILTER "-ClockDrift.RxPhase*"
                           PROPERTIES LABELS timing RUN_SERIAL TRUE)
    elseif(name STREQUAL "test_no_alloc")
      # The timer-clock cycle counts allocations only once the PLL has locked to a drive on its
      # own real-time clock, which a SCHED_OTHER loop beside the soak's User-Mode Linux and
      # another test may not do in 20 s (CI: no lock). Alone, it locks within a second here;
      # still labelled shell, so the sanitizer stages run it (alone there too).
      gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 TEST_FILTER "-NoAlloc.TimerClock*"
                           PROPERTIES LABELS ${dir})
      gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 TEST_FILTER "NoAlloc.TimerClock*"
                           PROPERTIES LABELS ${dir} RUN_SERIAL TRUE)
    elseif(name STREQUAL "test_production_learning")
      # The few-hundred-move daemon run takes minutes of stage time: the soak tier (label soak,
      # left out by STAGECTL_LONG=0); the shorter run and the rest stay in the normal tiers.
      gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 TEST_FILTER "-*Soak*"
                           PROPERTIES LABELS ${dir})
      gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 TEST_FILTER "*Soak*"
                           PROPERTIES LABELS soak)
    else()
      gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${dir})
    endif()
  endforeach()
endfunction()

stagectl_add_test_dir(core stagectl_core)
stagectl_add_test_dir(shell stagectl_shell)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/vcan/CMakeLists.txt)
  add_subdirectory(vcan)
endif()

# The command lines of the three binaries (help, version, --opt=value, bad input exits 2),
# and what stagectl's commands do (check-config, closed-form plan, log destination).
if(TARGET stagectl AND TARGET stagectld AND TARGET stagectl-emu)
  add_test(NAME cli_bad_arguments
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/bad_arguments.sh $<TARGET_FILE:stagectl>
                   $<TARGET_FILE:stagectld> $<TARGET_FILE:stagectl-emu> ${CMAKE_SOURCE_DIR}
                   ${PROJECT_VERSION})
  add_test(NAME cli_commands COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/commands.sh
                                     $<TARGET_FILE:stagectl> ${CMAKE_SOURCE_DIR})
  # The client commands against a running stagectld (docs/control.md).
  add_test(NAME cli_control COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/control.sh
                                    $<TARGET_FILE:stagectl> $<TARGET_FILE:stagectld>
                                    ${CMAKE_SOURCE_DIR})
  set_tests_properties(cli_bad_arguments cli_commands cli_control PROPERTIES LABELS cli TIMEOUT 120)
  # tools/plot renders a short `stagectl sim --trace` (and the daemon's trace format).
  add_test(NAME cli_plot COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/plot.sh $<TARGET_FILE:stagectl>
                                 ${CMAKE_SOURCE_DIR})
  set_tests_properties(cli_plot PROPERTIES LABELS cli TIMEOUT 180)
  # The report a finite run prints on a terminal, the JSON otherwise; sim's exit 3 on a fault.
  add_test(NAME cli_report COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/report.sh
                                   $<TARGET_FILE:stagectl> $<TARGET_FILE:stagectld>
                                   ${CMAKE_SOURCE_DIR})
  # tools/demo with these programs: its folder, the summary, the trace, the figures, the report.
  add_test(NAME cli_demo COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/demo.sh
                                 $<TARGET_FILE_DIR:stagectld> ${CMAKE_SOURCE_DIR})
  set_tests_properties(cli_report cli_demo PROPERTIES LABELS cli TIMEOUT 180)
  # Lockstep runs reproduce bit for bit, through a SIGSTOP too; the paced mode (--pace
  # realtime) beside a CPU hog keeps the wall's time without a trip (docs/daemon.md).
  add_test(NAME cli_lockstep_reproducible
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/lockstep_reproducible.sh
                   $<TARGET_FILE:stagectld> ${CMAKE_SOURCE_DIR})
  add_test(NAME cli_paced_beside_hog COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/paced_beside_hog.sh
                                             $<TARGET_FILE:stagectld> ${CMAKE_SOURCE_DIR})
  # Three demo runs: 3 s each when the machine is quiet, 25 s each at a load average of 16.
  set_tests_properties(cli_lockstep_reproducible PROPERTIES LABELS cli TIMEOUT 300)
  # Wall-clock rates, as the clock-drift runs: labelled timing, alone. Measured at a load
  # average of 12 (other builds) plus its two busy loops: 97.8-98.4 %; at 19, 57 %.
  set_tests_properties(cli_paced_beside_hog PROPERTIES LABELS timing TIMEOUT 120 RUN_SERIAL TRUE)
endif()
# tools/cycle-floor.c, tools/bench-loop's compute-time baseline: builds, calibrates, refuses.
add_test(NAME cli_cycle_floor COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/cycle_floor.sh
                                      ${CMAKE_SOURCE_DIR})
set_tests_properties(cli_cycle_floor PROPERTIES LABELS cli TIMEOUT 60)

# Layers: no include from a lower layer to a higher one (tests/layers/check_layers.py), and a
# tree with two violations that the check must refuse.
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME layers_include_edges
         COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/layers/check_layers.py
                 ${CMAKE_SOURCE_DIR})
add_test(NAME layers_check_refuses_violations
         COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/layers/check_layers.py
                 ${CMAKE_CURRENT_SOURCE_DIR}/layers/bad)
set_tests_properties(layers_include_edges layers_check_refuses_violations PROPERTIES LABELS layers)
set_tests_properties(layers_check_refuses_violations PROPERTIES PASS_REGULAR_EXPRESSION
                     "layers: 2 files checked, 2 problems")

# The repository's .clang-format holds for every C and C++ file (tests/format/check_format.sh);
# and the plain CMake build types compile with warnings as errors (tests/build/build_types.sh:
# a configure per type and the sources GCC 12 warned about at -O3; a minute of CPU).
add_test(NAME format_clang_format
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/format/check_format.sh ${CMAKE_SOURCE_DIR})
set_tests_properties(format_clang_format PROPERTIES LABELS format TIMEOUT 120)
add_test(NAME build_plain_cmake_types
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/build/build_types.sh ${CMAKE_SOURCE_DIR})
set_tests_properties(build_plain_cmake_types PROPERTIES LABELS build TIMEOUT 600)

# docs/results.md against a fresh tools/results run into the build tree (the committed table
# must be what the code produces; tests/cli/results_match_docs.py states the tolerance).
if(TARGET stagectl)
  add_test(NAME results_match_docs
           COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/cli/results_match_docs.py
                   $<TARGET_FILE_DIR:stagectl> ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}/results-test)
  set_tests_properties(results_match_docs PROPERTIES LABELS results TIMEOUT 1200)
  # The wafer-stage figures with the friction and ripple bases, asserted against the plant
  # files (two plants, eight sim runs, ~20 s of CPU).
  add_test(NAME results_wafer_stage_bases
           COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/cli/wafer_stage_bases.py
                   $<TARGET_FILE_DIR:stagectl> ${CMAKE_SOURCE_DIR})
  set_tests_properties(results_wafer_stage_bases PROPERTIES LABELS results TIMEOUT 600)
  # The papers' three-body case prints, digit for digit, the rows it printed before the basis
  # table (tests/data/three-body-rows.md; three sim runs, ~2 s).
  add_test(NAME results_three_body_unchanged
           COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/cli/three_body_unchanged.py
                   $<TARGET_FILE_DIR:stagectl> ${CMAKE_SOURCE_DIR})
  set_tests_properties(results_three_body_unchanged PROPERTIES LABELS results TIMEOUT 300)
endif()

# Installation (label install): `cmake --install` into a scratch prefix puts every file where
# the units expect it and `systemd-analyze verify` accepts the installed units
# (tests/install/test_install.sh; skipped with a message without systemd-analyze); and the DBC
# decodes a candump log to the codec's values (tests/install/test_dbc.py, with the codec's own
# decoder and encoder, tests/install/codec_candump.cpp).
add_executable(codec_candump ${CMAKE_CURRENT_SOURCE_DIR}/install/codec_candump.cpp)
target_link_libraries(codec_candump PRIVATE stagectl_core nlohmann_json::nlohmann_json
                                            stagectl_warnings)
add_test(NAME install_dbc_decode
         COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/install/test_dbc.py
                 ${CMAKE_SOURCE_DIR} $<TARGET_FILE:codec_candump> ${CMAKE_BINARY_DIR}/dbc-test)
set_tests_properties(install_dbc_decode PROPERTIES LABELS install TIMEOUT 60)
if(TARGET stagectl AND TARGET stagectld AND TARGET stagectl-emu)
  add_test(NAME install_layout_and_units
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/install/test_install.sh ${CMAKE_BINARY_DIR}
                   ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}/install-test)
  set_tests_properties(install_layout_and_units PROPERTIES LABELS install TIMEOUT 120
                       SKIP_REGULAR_EXPRESSION "SKIP: systemd-analyze not installed")
endif()
