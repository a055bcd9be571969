// colon3r-mapper: see mapper_service.hpp.
#include "colon3r/service/runtime.hpp"
#include "mapper_service.hpp"

int main(int argc, char** argv) {
  return colon3r::service::ServiceMain("mapper", argc, argv, &colon3r::service::RunMapper);
}
