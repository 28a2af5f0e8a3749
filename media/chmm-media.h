// Decoding of media files for the tools and tests, with GStreamer (decodebin ! audioconvert !
// audioresample ! appsink): the same decoders and resampler as the runtime pipelines, so features
// computed for training are the features the elements compute at run time. libchmm itself stays free
// of GStreamer; this small library is the bridge.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace chmm::media {

// Initialises GStreamer once (safe to call repeatedly).
void EnsureGstInit();

// The first audio stream of any file GStreamer can play, as mono at `rate` Hz, on the 16-bit integer
// scale (a float in [-32768, 32767]). Throws std::runtime_error("<path>: <reason>") for a missing,
// empty or unreadable file, or one without audio.
std::vector<float> DecodeAudio(const std::string& path, int rate = 16000);

struct VideoFrame {
  int64_t pts_ns = 0;       // presentation time from the stream
  int64_t duration_ns = 0;  // -1 when the stream does not say
  int width = 0;
  int height = 0;
  std::vector<uint8_t> rgb;  // packed RGB, width * 3 bytes a row, no padding
};

// Calls `on_frame` for every video frame in order; stops early when it returns false.
// Throws std::runtime_error("<path>: <reason>") when the file cannot be decoded or has no video.
void ForEachVideoFrame(const std::string& path, const std::function<bool(const VideoFrame&)>& on_frame);

}  // namespace chmm::media
