# colon3r::service_runtime — what every service process shares: flags, configuration, logger, DDS
# participant, signals, heartbeats, the trainer's control channel, the records <-> messages
# conversions, and the Prometheus text format of /metrics.
colon3r_add_library(service_runtime
  SOURCES src/runtime.cpp src/supervisor.cpp src/wire.cpp src/prometheus.cpp
  PUBLIC_DEPS colon3r::adaptation colon3r::transport colon3r::core
  PRIVATE_DEPS nlohmann_json::nlohmann_json)
