// The memory a run will need, estimated before anything is allocated, against
// the memory the machine (or the GPU) has free: a scene too large for it is an
// input error with the estimate in the message, not an allocation failure later.
#pragma once

#include <cstdint>
#include <string>

namespace kdem {

// Bytes per sphere of an engine: the seed-size hopper measured 1.12-1.13 kB
// (summary.json memory_bytes_per_particle: particle arrays twice, neighbour
// list, contact history, bins), with room for the list and history to grow.
constexpr double kEstimatedBytesPerSphere = 1500.0;

// The host memory this process can still take: MemAvailable of /proc/meminfo,
// or less where a cgroup (a container, a batch job) limits it; 0 when unknown.
std::uint64_t host_available_bytes();

// Throws InputError when `spheres` need more than `available` bytes (0: not
// known, no check). `what` names the input ("scene.toml: hopper.fill = ..."),
// `memory` the memory ("this machine's free memory", "GPU 0's free memory").
void check_memory_for(double spheres, std::uint64_t available, const std::string& what,
                      const std::string& memory);

}  // namespace kdem
