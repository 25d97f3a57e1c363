cmake_minimum_required(VERSION 3.25)
project(stagectl VERSION 0.1.0 LANGUAGES CXX)

# Build options. Everything comes from Debian packages (tools/setup installs them);
# nothing is vendored or downloaded at build time.
option(STAGECTL_TESTS "Build the unit and integration tests" ON)
option(STAGECTL_BENCHMARKS "Build the Google Benchmark programs" ON)
# Off for a consumer's build (a newer compiler's new warning must not stop it); tools/build and
# so CI turn it on.
option(STAGECTL_WERROR "Treat compiler warnings as errors" OFF)
set(STAGECTL_SANITIZE "" CACHE STRING "Sanitizers: empty, 'address,undefined' or 'thread'")
# The libFuzzer harnesses of tests/fuzz (tools/fuzz builds them): Clang only. Everything is
# built with coverage instrumentation (-fsanitize=fuzzer-no-link) and ASan+UBSan.
option(STAGECTL_FUZZ "Build the libFuzzer harnesses (Clang)" OFF)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)

add_library(stagectl_warnings INTERFACE)
target_compile_options(stagectl_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion)
if(STAGECTL_WERROR)
  target_compile_options(stagectl_warnings INTERFACE -Werror)
endif()

if(STAGECTL_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "STAGECTL_FUZZ needs Clang (libFuzzer): CXX=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
  if(NOT STAGECTL_SANITIZE)
    set(STAGECTL_SANITIZE "address,undefined")
  endif()
endif()
if(STAGECTL_SANITIZE)
  add_compile_options(-fsanitize=${STAGECTL_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${STAGECTL_SANITIZE})
endif()

# --- The pure core: no I/O, no clocks, no threads. Links Eigen only. ---------------------
# Layers, lowest first; tests/layers_test.py holds the include edges each layer may use.
set(STAGECTL_CORE_LAYERS schema dynamics trajectory concurrency can protocol control plant learning kinematics config
                         session sim)
set(STAGECTL_CORE_SOURCES "")
foreach(layer IN LISTS STAGECTL_CORE_LAYERS)
  file(GLOB layer_sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/${layer}/*.cpp)
  list(APPEND STAGECTL_CORE_SOURCES ${layer_sources})
endforeach()
add_library(stagectl_core STATIC ${STAGECTL_CORE_SOURCES})
add_library(stagectl::core ALIAS stagectl_core)
target_include_directories(stagectl_core PUBLIC ${CMAKE_SOURCE_DIR}/include)
target_link_libraries(stagectl_core PUBLIC Eigen3::Eigen PRIVATE stagectl_warnings)

# --- The Linux shell: YAML files, CAN sockets, threads, timers, signals, logging. --------
set(STAGECTL_SHELL_LAYERS os can/linux io emulator runtime)
set(STAGECTL_SHELL_SOURCES "")
foreach(layer IN LISTS STAGECTL_SHELL_LAYERS)
  file(GLOB layer_sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/${layer}/*.cpp)
  list(APPEND STAGECTL_SHELL_SOURCES ${layer_sources})
endforeach()
add_library(stagectl_shell STATIC ${STAGECTL_SHELL_SOURCES})
add_library(stagectl::shell ALIAS stagectl_shell)
target_link_libraries(stagectl_shell PUBLIC stagectl_core yaml-cpp spdlog::spdlog
                                            nlohmann_json::nlohmann_json Threads::Threads
                                            PkgConfig::SYSTEMD PRIVATE stagectl_warnings)
# The metrics' stagectl_build_info names the version.
set_source_files_properties(${CMAKE_SOURCE_DIR}/src/runtime/daemon_control.cpp PROPERTIES
                            COMPILE_DEFINITIONS STAGECTL_VERSION="${PROJECT_VERSION}")

# --- Executables: thin shells around the core. ---------------------------------------------
# Command lines on CLI11 (include/stagectl/io/cli.hpp); `--version` prints the project version.
foreach(app stagectl stagectld stagectl-emu)
  file(GLOB app_sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/apps/${app}/*.cpp)
  if(app_sources)
    add_executable(${app} ${app_sources})
    target_link_libraries(${app} PRIVATE stagectl_shell CLI11::CLI11 stagectl_warnings)
    target_compile_definitions(${app} PRIVATE STAGECTL_VERSION="${PROJECT_VERSION}")
  endif()
endforeach()

# --- Installation (GNUInstallDirs): what the units in systemd/ expect. ---------------------
# <prefix>/bin                       stagectl, stagectld, stagectl-emu
# <prefix>/lib/systemd/system        stagectld@.service, stagectl-emu@.service (ExecStart= and
#                                    Documentation= point at <prefix>, see below)
# <prefix>/lib/sysusers.d            stagectl.conf (the stagectl account the units run as)
# <prefix>/share/stagectl            config/ (the example configurations, plants, profiles, and
#                                    stagectl.dbc), tools/dbc-decode (finds ../config/stagectl.dbc)
# <prefix>/share/doc/stagectl        README.md, docs/*.md and figures, examples/network/
#                                    (the systemd-networkd files: copied to /etc by hand)
# The configurations the units read stay in /etc/stagectl (%i.yaml), whatever the prefix: they
# are the administrator's, so nothing is installed there; copy an example and edit it (README.md,
# "On a real stage"). The networkd files are examples for the same reason: installed into
# /usr/lib/systemd/network they would configure every can* interface on the host.
include(GNUInstallDirs)
set(STAGECTL_SYSTEMD_UNITDIR "lib/systemd/system" CACHE STRING
    "systemd system units, relative to the install prefix (Debian: /lib/systemd/system is /usr/lib/systemd/system)")
set(STAGECTL_SYSUSERSDIR "lib/sysusers.d" CACHE STRING "sysusers.d files, relative to the install prefix")
foreach(app stagectl stagectld stagectl-emu)
  if(TARGET ${app})
    install(TARGETS ${app} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  endif()
endforeach()
# The units name /usr/bin and /usr/share/doc/stagectl (what a Debian package installs and what
# a copy into /etc/systemd/system expects). They are rewritten at install time for the prefix
# actually used (cmake --install --prefix P), so the installed units start the installed
# binaries: unchanged for --prefix /usr.
file(GLOB STAGECTL_UNITS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/systemd/*.service)
install(CODE "set(STAGECTL_UNITS \"${STAGECTL_UNITS}\")
set(STAGECTL_UNITDIR_REL \"${STAGECTL_SYSTEMD_UNITDIR}\")
set(STAGECTL_BINDIR_REL \"${CMAKE_INSTALL_BINDIR}\")
set(STAGECTL_DOCDIR_REL \"${CMAKE_INSTALL_DOCDIR}\")")
install(CODE [[
  # Run by cmake --install: CMAKE_INSTALL_PREFIX is the prefix of this install (--prefix).
  set(unitdir "${CMAKE_INSTALL_PREFIX}/${STAGECTL_UNITDIR_REL}")
  foreach(unit IN LISTS STAGECTL_UNITS)
    get_filename_component(name "${unit}" NAME)
    file(READ "${unit}" text)
    string(REPLACE "/usr/bin/" "${CMAKE_INSTALL_PREFIX}/${STAGECTL_BINDIR_REL}/" text "${text}")
    string(REPLACE "/usr/share/doc/stagectl/" "${CMAKE_INSTALL_PREFIX}/${STAGECTL_DOCDIR_REL}/"
           text "${text}")
    message(STATUS "Installing: $ENV{DESTDIR}${unitdir}/${name}")
    file(WRITE "$ENV{DESTDIR}${unitdir}/${name}" "${text}")
    list(APPEND CMAKE_INSTALL_MANIFEST_FILES "$ENV{DESTDIR}${unitdir}/${name}")
  endforeach()
]])
install(FILES systemd/stagectl.sysusers DESTINATION ${STAGECTL_SYSUSERSDIR} RENAME stagectl.conf)
install(DIRECTORY config/ DESTINATION ${CMAKE_INSTALL_DATADIR}/stagectl/config
        FILES_MATCHING PATTERN "*.yaml" PATTERN "*.dbc")
install(PROGRAMS tools/dbc-decode DESTINATION ${CMAKE_INSTALL_DATADIR}/stagectl/tools)
install(FILES README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(DIRECTORY docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(DIRECTORY systemd/network/ DESTINATION ${CMAKE_INSTALL_DOCDIR}/examples/network)

if(STAGECTL_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(STAGECTL_BENCHMARKS)
  add_subdirectory(bench)
endif()
if(STAGECTL_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
