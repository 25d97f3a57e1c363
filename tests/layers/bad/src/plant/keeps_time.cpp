// A core file that keeps time: the layer check must refuse it.
#include <chrono>
