// Fuzz target: SimCol3D's text files. The first byte picks the parser (cam.txt, the positions
// file, the quaternions file), the rest is the file.
#include <cmath>

#include "colon3r/data/simcol3d.hpp"
#include "fuzz_target.hpp"

COLON3R_FUZZ_TARGET(simcol3d) {
  if (size == 0) return false;
  const std::string text(reinterpret_cast<const char*>(data) + 1, size - 1);
  switch (data[0] % 3) {
    case 0: {
      auto cam = colon3r::data::ParseSimcolCam(text, "cam.txt");
      if (!cam.ok()) return false;
      return colon3r::data::SimcolCameraSpec(*cam, 475, 475, "cam.txt").ok();
    }
    case 1:
      return colon3r::data::ParseSimcolPositions(text, "SavedPosition_S1.txt").ok();
    default:
      return colon3r::data::ParseSimcolQuaternions(text, "SavedRotationQuaternion_S1.txt").ok();
  }
}

COLON3R_FUZZ_SEEDS(simcol3d) {
  colon3r::data::CameraSpec pinhole;
  pinhole.width = pinhole.height = 475;
  pinhole.fx = pinhole.fy = 227.6;
  pinhole.cx = pinhole.cy = 237.5;
  return {{"cam.txt", std::string(1, '\0') + colon3r::data::FormatSimcolCam(pinhole)},
          {"released-cam.txt", std::string(1, '\0') + "227.60416 0 227.60416 0 237.5 237.5 0 0 1\n"},
          {"positions.txt", std::string(1, '\1') + "0.1 2 -3\n0.2 2.5 -3.1\n1e-3 0 4\n"},
          {"quaternions.txt", std::string(1, '\2') + "0 0 0 1\n0.1 0.2 0.3 0.927\n"}};
}
