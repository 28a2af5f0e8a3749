#include "chmm-media.h"

#include <gst/app/gstappsink.h>
#include <gst/gst.h>
#include <gst/video/video.h>
#include <sys/stat.h>

#include <cerrno>
#include <cstring>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>

namespace chmm::media {

void EnsureGstInit() {
  static std::once_flag once;
  std::call_once(once, [] { gst_init(nullptr, nullptr); });
}

namespace {

enum class Kind { kAudio, kVideo };

struct PipelineDeleter {
  void operator()(GstElement* p) const {
    gst_element_set_state(p, GST_STATE_NULL);
    gst_object_unref(p);
  }
};
using PipelinePtr = std::unique_ptr<GstElement, PipelineDeleter>;

// What decodebin's pad-added callback needs: where to link the wanted stream, where to park the rest.
struct Linker {
  GstElement* pipeline;
  GstElement* target;  // first element of the conversion chain
  Kind kind;
  bool linked = false;
};

const char* KindName(Kind k) { return k == Kind::kAudio ? "audio" : "video"; }

void OnPadAdded(GstElement*, GstPad* pad, gpointer user) {
  auto* l = static_cast<Linker*>(user);
  GstCaps* caps = gst_pad_get_current_caps(pad);
  if (!caps) caps = gst_pad_query_caps(pad, nullptr);
  const gchar* media = gst_structure_get_name(gst_caps_get_structure(caps, 0));
  const bool wanted = g_str_has_prefix(media, l->kind == Kind::kAudio ? "audio/" : "video/");
  gst_caps_unref(caps);
  if (wanted && !l->linked) {
    GstPad* sink = gst_element_get_static_pad(l->target, "sink");
    if (gst_pad_link(pad, sink) == GST_PAD_LINK_OK) l->linked = true;
    gst_object_unref(sink);
    return;
  }
  // Any other stream goes to a fakesink so that it does not stop the pipeline as not-linked.
  GstElement* fake = gst_element_factory_make("fakesink", nullptr);
  g_object_set(fake, "sync", FALSE, "async", FALSE, nullptr);
  gst_bin_add(GST_BIN(l->pipeline), fake);
  gst_element_sync_state_with_parent(fake);
  GstPad* sink = gst_element_get_static_pad(fake, "sink");
  gst_pad_link(pad, sink);
  gst_object_unref(sink);
}

void OnNoMorePads(GstElement* decodebin, gpointer user) {
  auto* l = static_cast<Linker*>(user);
  if (!l->linked) {
    GST_ELEMENT_ERROR(decodebin, STREAM, WRONG_TYPE, ("the file has no %s stream", KindName(l->kind)),
                      (nullptr));
  }
}

GstElement* Make(const char* factory) {
  GstElement* e = gst_element_factory_make(factory, nullptr);
  if (!e) {
    throw std::runtime_error(std::string("GStreamer element '") + factory +
                             "' is missing: install gstreamer1.0-plugins-base/-good/-bad and gstreamer1.0-libav");
  }
  return e;
}

void CheckReadable(const std::string& path) {
  struct stat st;
  if (stat(path.c_str(), &st) != 0) throw std::runtime_error(path + ": " + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) throw std::runtime_error(path + ": not a regular file");
  if (st.st_size == 0) throw std::runtime_error(path + ": empty file");
}

// Runs filesrc ! decodebin ! <convert chain> ! capsfilter(caps) ! appsink and hands every sample to
// on_sample (return false to stop). Errors on the bus become std::runtime_error naming the file.
template <typename OnSample>
void Run(const std::string& path, Kind kind, const std::string& caps_str, OnSample&& on_sample) {
  EnsureGstInit();
  CheckReadable(path);
  PipelinePtr pipeline(gst_pipeline_new(nullptr));
  gst_object_ref_sink(pipeline.get());
  GstElement* src = Make("filesrc");
  GstElement* dec = Make("decodebin");
  GstElement* conv = Make(kind == Kind::kAudio ? "audioconvert" : "videoconvert");
  GstElement* mid = Make(kind == Kind::kAudio ? "audioresample" : "identity");
  GstElement* filter = Make("capsfilter");
  GstElement* sink = Make("appsink");
  g_object_set(src, "location", path.c_str(), nullptr);
  GstCaps* caps = gst_caps_from_string(caps_str.c_str());
  g_object_set(filter, "caps", caps, nullptr);
  gst_caps_unref(caps);
  g_object_set(sink, "sync", FALSE, "max-buffers", 8, "drop", FALSE, nullptr);
  gst_bin_add_many(GST_BIN(pipeline.get()), src, dec, conv, mid, filter, sink, nullptr);
  if (!gst_element_link(src, dec) || !gst_element_link_many(conv, mid, filter, sink, nullptr)) {
    throw std::runtime_error(path + ": cannot build the decoding pipeline");
  }
  Linker linker{pipeline.get(), conv, kind};
  g_signal_connect(dec, "pad-added", G_CALLBACK(OnPadAdded), &linker);
  g_signal_connect(dec, "no-more-pads", G_CALLBACK(OnNoMorePads), &linker);

  GstBus* bus = gst_element_get_bus(pipeline.get());
  std::unique_ptr<GstBus, decltype(&gst_object_unref)> bus_ref(bus, gst_object_unref);
  auto check_bus = [&](GstClockTime wait) {
    GstMessage* msg = gst_bus_timed_pop_filtered(bus, wait, GST_MESSAGE_ERROR);
    if (!msg) return;
    GError* err = nullptr;
    gst_message_parse_error(msg, &err, nullptr);
    std::string why = err ? err->message : "unknown error";
    if (err) g_error_free(err);
    gst_message_unref(msg);
    if (why.find("determine type") != std::string::npos || why.find("not enough data") != std::string::npos) {
      why = "not a media file GStreamer can decode (" + why + ")";
    }
    throw std::runtime_error(path + ": " + why);
  };

  if (gst_element_set_state(pipeline.get(), GST_STATE_PLAYING) == GST_STATE_CHANGE_FAILURE) {
    check_bus(0);
    throw std::runtime_error(path + ": cannot start decoding");
  }
  GstAppSink* app = GST_APP_SINK(sink);
  // A decoder that stops producing without an error or EOS must not hang the caller.
  constexpr gint64 kStallUs = 30 * G_USEC_PER_SEC;
  gint64 last_progress = g_get_monotonic_time();
  while (true) {
    GstSample* sample = gst_app_sink_try_pull_sample(app, 100 * GST_MSECOND);
    if (!sample) {
      check_bus(0);
      if (gst_app_sink_is_eos(app)) break;
      if (g_get_monotonic_time() - last_progress > kStallUs) {
        throw std::runtime_error(path + ": decoding stalled (no data for 30 s)");
      }
      continue;
    }
    last_progress = g_get_monotonic_time();
    bool go_on = true;
    try {
      go_on = on_sample(sample);
    } catch (...) {
      gst_sample_unref(sample);
      throw;
    }
    gst_sample_unref(sample);
    if (!go_on) return;
  }
  check_bus(0);
}

}  // namespace

std::vector<float> DecodeAudio(const std::string& path, int rate) {
  if (rate < 1000 || rate > 192000) throw std::invalid_argument("DecodeAudio: rate out of range");
  std::vector<float> out;
  const std::string caps =
      "audio/x-raw,format=F32LE,layout=interleaved,channels=1,rate=" + std::to_string(rate);
  Run(path, Kind::kAudio, caps, [&](GstSample* sample) {
    GstBuffer* buf = gst_sample_get_buffer(sample);
    GstMapInfo map;
    if (!buf || !gst_buffer_map(buf, &map, GST_MAP_READ)) return true;
    const auto* f = reinterpret_cast<const float*>(map.data);
    const size_t n = map.size / sizeof(float);
    const size_t old = out.size();
    out.resize(old + n);
    // GStreamer's float scale is [-1, 1]; the front end works on the 16-bit integer scale.
    for (size_t i = 0; i < n; ++i) out[old + i] = f[i] * 32768.0f;
    gst_buffer_unmap(buf, &map);
    return true;
  });
  return out;
}

void ForEachVideoFrame(const std::string& path, const std::function<bool(const VideoFrame&)>& on_frame) {
  VideoFrame frame;
  Run(path, Kind::kVideo, "video/x-raw,format=RGB", [&](GstSample* sample) {
    GstBuffer* buf = gst_sample_get_buffer(sample);
    GstVideoInfo info;
    if (!buf || !gst_video_info_from_caps(&info, gst_sample_get_caps(sample))) {
      throw std::runtime_error(path + ": decoder gave a frame without video caps");
    }
    GstVideoFrame vf;
    if (!gst_video_frame_map(&vf, &info, buf, GST_MAP_READ)) {
      throw std::runtime_error(path + ": cannot map a decoded frame");
    }
    frame.width = GST_VIDEO_FRAME_WIDTH(&vf);
    frame.height = GST_VIDEO_FRAME_HEIGHT(&vf);
    // Stream time, so a container whose timestamps start late (MPEG-PS) still starts at 0.
    frame.pts_ns = -1;
    if (GST_BUFFER_PTS_IS_VALID(buf)) {
      const GstSegment* seg = gst_sample_get_segment(sample);
      const GstClockTime st =
          seg ? gst_segment_to_stream_time(seg, GST_FORMAT_TIME, GST_BUFFER_PTS(buf)) : GST_BUFFER_PTS(buf);
      frame.pts_ns = GST_CLOCK_TIME_IS_VALID(st) ? static_cast<int64_t>(st) : -1;
    }
    frame.duration_ns =
        GST_BUFFER_DURATION_IS_VALID(buf) ? static_cast<int64_t>(GST_BUFFER_DURATION(buf)) : -1;
    const int row = frame.width * 3;
    const int stride = GST_VIDEO_FRAME_PLANE_STRIDE(&vf, 0);
    const auto* data = static_cast<const uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(&vf, 0));
    frame.rgb.resize(static_cast<size_t>(row) * frame.height);
    for (int y = 0; y < frame.height; ++y) {
      std::memcpy(frame.rgb.data() + static_cast<size_t>(y) * row, data + static_cast<size_t>(y) * stride, row);
    }
    gst_video_frame_unmap(&vf);
    return on_frame(frame);
  });
}

}  // namespace chmm::media
