#pragma once
// A control header that reaches up into the runtime: the layer check must refuse it.
#include "stagectl/runtime/daemon.hpp"
