# Tests that need a SocketCAN vcan0. They run through tools/uml-run, which uses the host's vcan0
# when it has one and otherwise boots User-Mode Linux (docs/vcan-harness.md). Run them with
#   ctest -L vcan
# STAGECTL_REQUIRE_VCAN=1 turns the "no vcan0" skip of test_socketcan into a failure, so this
# test cannot pass without having exercised a real CAN socket.
set(STAGECTL_UML_RUN ${CMAKE_SOURCE_DIR}/tools/uml-run)

# The harness itself: exit status, stdout/stderr, environment and working directory make it
# through the guest.
add_test(NAME vcan_uml_run_selftest
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/uml_run_selftest.sh ${STAGECTL_UML_RUN})
set_tests_properties(vcan_uml_run_selftest PROPERTIES LABELS vcan TIMEOUT 600)

if(TARGET test_socketcan)
  add_test(NAME vcan_socketcan COMMAND ${STAGECTL_UML_RUN} --timeout 540 --
                                       $<TARGET_FILE:test_socketcan>)
  set_tests_properties(vcan_socketcan PROPERTIES LABELS vcan TIMEOUT 600
                                                 ENVIRONMENT STAGECTL_REQUIRE_VCAN=1)
endif()

# stagectld and stagectl-emu as separate processes over vcan0, in lockstep.
# learning: ≥ 20 s of simulated moves, θ and errors against `stagectl sim`; emulator_killed:
# peer_lost after safety.peer_timeout_s, the finite run ends in a fault (exit 3); garbage:
# cansend/cangen frames counted and ignored; sigterm: a controlled stop, candump's last
# actuator frame has enable = 0 and zero force; stop_at_speed: SIGTERM at 1 m/s, the stop's
# begin velocity, rest position and the stage there; drive_watchdog: a SIGKILLed daemon, the
# drive disables itself after --command-timeout-cycles; fault_exit: a drive fault disables in
# the detection cycle and ends the run (exit 3); two_buses: actuator frames on vcan1, encoder
# frames on vcan0 (can.tx_interface / can.rx_interface), learning as in the learning test;
# reload: SIGHUP after a kp change in the YAML is applied (and named), an invalid file is not.
# The learning tests are the long ones: 230 000 (learning) and 115 000 (two_buses) lockstep
# cycles at 700–1600 cycles/s under UML here (docs/vcan-harness.md, "Where a lockstep cycle's
# time goes"), 2.5–6 min; the others take 0.5–2 min. The limits leave a factor of 3 or more
# for a loaded machine.
if(TARGET stagectld AND TARGET stagectl-emu AND TARGET stagectl)
  foreach(t learning emulator_killed garbage sigterm stop_at_speed drive_watchdog fault_exit
            two_buses reload)
    if(t STREQUAL "learning" OR t STREQUAL "two_buses")
      set(uml_timeout 1200)
    else()
      set(uml_timeout 600)
    endif()
    math(EXPR ctest_timeout "${uml_timeout} + 100")
    add_test(NAME vcan_daemon_${t}
             COMMAND ${STAGECTL_UML_RUN} --timeout ${uml_timeout} --
                     ${CMAKE_CURRENT_SOURCE_DIR}/test_daemon_${t}.sh $<TARGET_FILE:stagectld>
                     $<TARGET_FILE:stagectl-emu> $<TARGET_FILE:stagectl> ${CMAKE_SOURCE_DIR})
    set_tests_properties(vcan_daemon_${t} PROPERTIES LABELS vcan TIMEOUT ${ctest_timeout})
  endforeach()
endif()

# restart: the learned θ persisted at SIGTERM is the next run's initial θ, bit for bit
# (docs/state.md). Two short runs: well under a minute in User-Mode Linux.
if(TARGET stagectld AND TARGET stagectl-emu AND TARGET stagectl)
  add_test(NAME vcan_daemon_restart
           COMMAND ${STAGECTL_UML_RUN} --timeout 300 --
                   ${CMAKE_CURRENT_SOURCE_DIR}/test_daemon_restart.sh $<TARGET_FILE:stagectld>
                   $<TARGET_FILE:stagectl-emu> $<TARGET_FILE:stagectl> ${CMAKE_SOURCE_DIR})
  set_tests_properties(vcan_daemon_restart PROPERTIES LABELS vcan TIMEOUT 400)
endif()

# soak: 10 minutes of wall time (STAGECTL_SOAK_S) of lockstep over vcan0, learning on, random
# moves and profiles, control-socket traffic and a fault every 30 s (drop, corrupt, fault bit),
# each recovered; then the faults, θ's trust region, the frame counters and the daemon's RSS,
# threads and file descriptors are checked (docs/testing.md). COST puts it first in a parallel
# ctest run, so that the other tests run beside it rather than after it.
if(TARGET stagectld AND TARGET stagectl-emu AND TARGET stagectl)
  add_test(NAME vcan_daemon_soak
           COMMAND ${STAGECTL_UML_RUN} --timeout 1100 --
                   ${CMAKE_CURRENT_SOURCE_DIR}/test_daemon_soak.sh $<TARGET_FILE:stagectld>
                   $<TARGET_FILE:stagectl-emu> $<TARGET_FILE:stagectl> ${CMAKE_SOURCE_DIR})
  set_tests_properties(vcan_daemon_soak PROPERTIES LABELS "vcan;soak" TIMEOUT 1200 COST 10000)
endif()
