#pragma once
// Daemon::Impl, private to src/runtime: what the Daemon owns. The service features (control
// socket, persisted state, live retuning, traces, commanded motion) each live in their own
// daemon_<feature>.{hpp,cpp} and see the rest through this struct.

#include <memory>
#include <mutex>
#include <string>

#include "control_handlers.hpp"
#include "stagectl/can/linux/split_transport.hpp"
#include "stagectl/can/linux/virtual_bus.hpp"
#include "stagectl/runtime/daemon.hpp"

namespace stagectl {

class DaemonControl;
class DaemonState;
class DaemonReload;
class DaemonTrace;
class DaemonMotion;

struct Daemon::Impl {
  DaemonOptions options;
  // The control commands' handlers, which each feature adds in its constructor (before the
  // features: it outlives them).
  ControlHandlers handlers;
  std::unique_ptr<ServoSession> session;
  std::unique_ptr<SpscRing<RtSample>> ring;
  std::unique_ptr<SpscRing<LoopRequest>> commands;
  std::mutex command_mutex;  // serialises the command queue's producers (never the loop)
  std::unique_ptr<TripleBuffer<ThetaTarget>> theta;
  std::unique_ptr<RtStats> stats;
  std::unique_ptr<VirtualBus> bus;
  std::unique_ptr<VirtualBus> bus_rx;  // a bus per direction: the encoder frames' bus
  std::unique_ptr<CanTransport> transport;
  std::unique_ptr<CanTransport> emulator_transport;
  std::unique_ptr<EmulatorCore> emulator_core;
  std::unique_ptr<EmulatorRunner> emulator_runner;
  std::unique_ptr<LearningWorker> worker;
  std::unique_ptr<RtLoop> loop;
  bool virtual_bus = false;
  std::string tx_interface;  // resolved (can.tx_interface, else can.interface)
  std::string rx_interface;
  SplitTransport* split = nullptr;  // == transport when the two directions use two buses

  // The service features, each in its own daemon_<feature>.cpp. Built last in the
  // constructor (after the loop), begun in run() before the loop starts, ticked by the
  // supervising thread at every poll (~20 ms), ended after every thread stopped.
  std::unique_ptr<DaemonControl> control;  // the control socket, metrics

  std::unique_ptr<DaemonState> state;  // the persisted θ

  std::unique_ptr<DaemonReload> reload;  // live retuning

  std::unique_ptr<DaemonTrace> trace;  // trace recording, trigger capture

  std::unique_ptr<DaemonMotion> motion;  // moves and profiles on command

  ~Impl();
};

}  // namespace stagectl
