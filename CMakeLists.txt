cmake_minimum_required(VERSION 3.25)
project(stagectl VERSION 0.1.0 LANGUAGES CXX)

# Build options. Everything comes from Debian packages (tools/setup installs them);
# nothing is vendored or downloaded at build time.
option(STAGECTL_TESTS "Build the unit and integration tests" ON)
option(STAGECTL_BENCHMARKS "Build the Google Benchmark programs" ON)
option(STAGECTL_WERROR "Treat compiler warnings as errors" ON)
set(STAGECTL_SANITIZE "" CACHE STRING "Sanitizers: empty, 'address,undefined' or 'thread'")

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

if(STAGECTL_SANITIZE)
  add_compile_options(-fsanitize=${STAGECTL_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${STAGECTL_SANITIZE})
endif()

# --- The pure core: no I/O, no clocks, no threads. Links Eigen only. ---------------------
# Layers, lowest first; tests/layers_test.py holds the include edges each layer may use.
set(STAGECTL_CORE_LAYERS schema dynamics trajectory concurrency can protocol control plant learning config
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

if(STAGECTL_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(STAGECTL_BENCHMARKS)
  add_subdirectory(bench)
endif()
