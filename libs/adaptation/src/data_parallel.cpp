#include "colon3r/adaptation/data_parallel.hpp"

#include <c10/util/Exception.h>

#include <chrono>
#include <cstdlib>
#include <exception>

// Gloo is part of Debian's LibTorch 1.13 (with libgloo-dev for the headers) and of the PyTorch
// wheels; without it this file compiles to the refusal below.
#if defined(USE_C10D_GLOO) && __has_include(<gloo/context.h>) && \
    __has_include(<torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>)
#define COLON3R_HAVE_GLOO 1
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#endif

namespace colon3r::adaptation {

struct DataParallel::Impl {
#ifdef COLON3R_HAVE_GLOO
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> group;
#endif
};

DataParallel::DataParallel(DataParallelOptions options)
    : options_(std::move(options)), impl_(std::make_unique<Impl>()) {}

DataParallel::~DataParallel() = default;

Result<std::unique_ptr<DataParallel>> DataParallel::Connect(const DataParallelOptions& o) {
  const std::string where = "pipeline.data_parallel (rank " + std::to_string(o.rank) + " of " +
                            std::to_string(o.ranks) + ")";
  if (o.ranks < 1 || o.rank < 0 || o.rank >= o.ranks) {
    return InvalidArgumentError(where + ": the rank must be in [0, ranks)");
  }
  const size_t colon = o.store.rfind(':');
  int port = 0;
  if (colon != std::string::npos && colon > 0) port = std::atoi(o.store.c_str() + colon + 1);
  if (port <= 0 || port > 65535) {
    return InvalidArgumentError(where + ": store '" + o.store + "': expected host:port");
  }
  const std::string host = o.store.substr(0, colon);
  if (!(o.timeout_s > 0)) return InvalidArgumentError(where + ": timeout_s must be > 0");
  std::unique_ptr<DataParallel> dp(new DataParallel(o));
  if (o.ranks == 1) return dp;
#ifdef COLON3R_HAVE_GLOO
  const auto timeout = std::chrono::milliseconds(static_cast<int64_t>(o.timeout_s * 1000));
  try {
    c10d::TCPStoreOptions so;
    so.port = static_cast<uint16_t>(port);
    so.isServer = o.rank == 0;
    so.numWorkers = static_cast<size_t>(o.ranks);
    so.waitWorkers = true;
    so.timeout = timeout;
    dp->impl_->store = c10::make_intrusive<c10d::TCPStore>(host, so);
    auto options = c10d::ProcessGroupGloo::Options::create();
    // GLOO_SOCKET_IFNAME (as in PyTorch) names the interface on machines with several; else the
    // address the store's host resolves to on loopback, or this host's own name.
    if (const char* ifname = std::getenv("GLOO_SOCKET_IFNAME"); ifname != nullptr && *ifname) {
      options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
    } else if (host == "127.0.0.1" || host == "localhost") {
      options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
    } else {
      options->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    }
    options->timeout = timeout;
    dp->impl_->group =
        c10::make_intrusive<c10d::ProcessGroupGloo>(dp->impl_->store, o.rank, o.ranks, options);
  } catch (const std::exception& e) {
    return UnavailableError(where + ": rendezvous through " + o.store + " failed: " + e.what());
  }
  return dp;
#else
  return UnimplementedError(where + ": this build has no Gloo (LibTorch without c10d Gloo, or "
                            "libgloo-dev missing at build time): only ranks: 1");
#endif
}

Status DataParallel::AllReduceSum(std::vector<at::Tensor>& tensors) {
  if (options_.ranks == 1 || tensors.empty()) return OkStatus();
#ifdef COLON3R_HAVE_GLOO
  try {
    // One flat buffer per dtype: one collective instead of one per tensor.
    for (const at::ScalarType dtype : {at::kFloat, at::kDouble}) {
      std::vector<size_t> index;
      std::vector<at::Tensor> parts;
      for (size_t i = 0; i < tensors.size(); ++i) {
        if (tensors[i].scalar_type() != dtype) continue;
        index.push_back(i);
        parts.push_back(tensors[i].reshape({-1}));
      }
      if (parts.empty()) continue;
      std::vector<at::Tensor> flat = {at::cat(parts)};
      const auto start = std::chrono::steady_clock::now();
      impl_->group->allreduce(flat)->wait();
      timing_.seconds +=
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      ++timing_.collectives;
      int64_t offset = 0;
      for (size_t i : index) {
        const int64_t n = tensors[i].numel();
        tensors[i] = flat[0].narrow(0, offset, n).view(tensors[i].sizes());
        offset += n;
      }
    }
  } catch (const std::exception& e) {
    return UnavailableError("pipeline.data_parallel: rank " + std::to_string(options_.rank) +
                            " of " + std::to_string(options_.ranks) +
                            ": all-reduce failed (a rank was lost or timed out): " + e.what());
  }
  return OkStatus();
#else
  return UnimplementedError("pipeline.data_parallel: this build has no Gloo");
#endif
}

}  // namespace colon3r::adaptation
