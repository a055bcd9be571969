// Process-wide on / off switches of the fast paths (the fused kernels, the concurrent heads),
// read from the environment so that every process of a run (the services inherit it) can be
// switched without a rebuild, and an A/B benchmark or a failed GPU test can turn one path off.
#pragma once

namespace colon3r {

// The start value of a switch from environment variable `name`: `unset` when unset or empty,
// true for "on" / "1", false for "off" / "0"; any other value is refused at once
// (COLON3R_CHECK naming the variable and the values it takes).
bool OnOffFromEnvironment(const char* name, bool unset);

}  // namespace colon3r
