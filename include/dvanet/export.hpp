// Symbol visibility of the dvanet-cl library. libdvanet.so is built with -fvisibility=hidden and a
// linker version script (cmake/dvanet.map), so only what is marked DVANET_API here and lives in
// namespace dvanet is exported: the public API of include/dvanet/. Everything else (dvanet::rt, ops,
// net, io, the embedded kernels, the C++ standard library templates it instantiates) stays inside
// the library. ABI rule: docs/architecture.md, "Packaging and ABI".
#pragma once

#if defined(__GNUC__) || defined(__clang__)
#define DVANET_API __attribute__((visibility("default")))
#else
#define DVANET_API
#endif
