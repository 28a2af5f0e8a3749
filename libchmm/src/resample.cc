// Linear-interpolation frame-rate conversion; the conventions are in resample.h.
#include "chmm/resample.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace chmm {

namespace {

void CheckRates(double in_rate, double out_rate) {
  if (!(std::isfinite(in_rate) && in_rate > 0.0 && std::isfinite(out_rate) && out_rate > 0.0)) {
    throw std::invalid_argument("resample: frame rates " + std::to_string(in_rate) + " and " +
                                std::to_string(out_rate) + " must be positive and finite");
  }
}

}  // namespace

Eigen::MatrixXf ResampleLinear(const Eigen::MatrixXf& in, double in_rate, double out_rate,
                               int64_t out_frames) {
  CheckRates(in_rate, out_rate);
  if (out_frames < 0) {
    throw std::invalid_argument("resample: " + std::to_string(out_frames) + " output frames asked");
  }
  if (in.rows() == 0 && out_frames > 0) {
    throw std::invalid_argument("resample: no input frames to make " + std::to_string(out_frames) +
                                " output frames from");
  }
  Eigen::MatrixXf out(out_frames, in.cols());
  const Eigen::Index last = in.rows() - 1;
  for (int64_t j = 0; j < out_frames; ++j) {
    // j * in_rate is exact for integer rates, so 25 <-> 100 positions (j / 4, 4 j) are exact.
    const double p = static_cast<double>(j) * in_rate / out_rate;
    if (p >= static_cast<double>(last)) {
      out.row(j) = in.row(last);
      continue;
    }
    const Eigen::Index i = static_cast<Eigen::Index>(std::floor(p));
    const double f = p - static_cast<double>(i);
    if (f == 0.0) {
      out.row(j) = in.row(i);
    } else {
      out.row(j) =
          ((1.0 - f) * in.row(i).cast<double>() + f * in.row(i + 1).cast<double>()).cast<float>();
    }
  }
  return out;
}

Eigen::MatrixXf VideoToAudioRate(const Eigen::MatrixXf& video, int64_t audio_frames) {
  return ResampleLinear(video, kVideoFrameRate, kAudioFrameRate, audio_frames);
}

Eigen::MatrixXf AudioToVideoRate(const Eigen::MatrixXf& audio, int64_t video_frames) {
  return ResampleLinear(audio, kAudioFrameRate, kVideoFrameRate, video_frames);
}

int64_t ResampledLength(int64_t in_frames, double in_rate, double out_rate) {
  CheckRates(in_rate, out_rate);
  if (in_frames <= 0) return 0;
  // The smallest j with j / out_rate >= in_frames / in_rate, i.e. j * in_rate >= in_frames *
  // out_rate.
  int64_t j = static_cast<int64_t>(std::ceil(static_cast<double>(in_frames) * out_rate / in_rate));
  while (j > 0 && static_cast<double>(j - 1) * in_rate >= static_cast<double>(in_frames) * out_rate)
    --j;
  while (static_cast<double>(j) * in_rate < static_cast<double>(in_frames) * out_rate) ++j;
  return j;
}

}  // namespace chmm
