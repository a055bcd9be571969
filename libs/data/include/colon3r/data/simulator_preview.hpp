// A contact sheet of a sequence for eyeballing simulator output (or any Sequence with depth).
#pragma once

#include <string>

#include "colon3r/core/status.hpp"
#include "colon3r/data/sequence.hpp"

namespace colon3r::data {

// Writes a PNG with one column per frame (at most 8, evenly spaced over the sequence): the RGB
// frame on top, its depth below colour-mapped with TURBO over the sequence's valid depth range
// (invalid pixels black), each labelled "#<index> t=<seconds>" and the depth row with its range
// in cm. Frames without depth get a black depth tile. Written atomically (a reader sees the old
// file or the whole new one). InvalidArgument for an empty sequence or frames that are not
// CV_8UC3; IoError when the file cannot be written.
Status WriteContactSheet(const Sequence& sequence, const std::string& png_path);

}  // namespace colon3r::data
