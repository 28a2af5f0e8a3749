// Frame-rate conversion of feature sequences between the video rate (25 Hz) and the audio frame
// rate (100 Hz). The paper up-samples its 90 visual features to 100 Hz to meet the MFCCs (Sec. 5);
// the visual parameters the A/V conversion predicts at 100 Hz come back to 25 Hz for the video.
//
// Vocabulary and time convention (one for both streams and both directions):
//   frame        one row of a feature matrix (rows = frames, columns = feature dimensions).
//   frame time   the instant a frame stands for: the START of its interval, which is also its
//                GStreamer PTS.
//                  video frame k  covers [40k, 40k + 40) ms     -> at 40k ms;
//                  audio frame t  has its window over [10t, 10t + 25) ms (mfcc.h) -> at 10t ms,
//                                 the PTS mfccextract gives it.
//                Placing both at their centres instead (40k + 20, 10t + 12.5 ms) would move the
//                audio 7.5 ms earlier relative to the video, under one audio frame; start times
//                keep 4 audio frames exactly on each video frame and match the timestamps in the
//                pipelines.
//   position     a time in input frames: time * input rate. Output frame j of a stream at out_rate
//                is at position p = j * in_rate / out_rate.
//
// ResampleLinear gives output frame j the linear interpolation of input frames floor(p) and
// floor(p) + 1; before input frame 0 and past the last input frame it holds the end frame (no
// extrapolation, which would overshoot on noisy features). Hence:
//   25 -> 100 Hz  audio frame 4k + i = (1 - i/4) video_k + (i/4) video_{k+1}, i = 0..3;
//   100 -> 25 Hz  video frame k = audio frame 4k: sampled at the video frame times.
// 25 -> 100 -> 25 is therefore the identity, exactly; 100 -> 25 -> 100 is exact for signals linear
// between video frame times and otherwise off by linear interpolation's error, at most
// (2 pi f * 40 ms)^2 / 8 of the amplitude of a sinusoid at f Hz (0.8% at 1 Hz, 3.2% at 2 Hz).
// Averaging the 4 audio frames of each video frame was not chosen: their mean belongs to 40k + 15
// ms, so it would delay the video by 3/8 of a frame and turn 25 -> 100 -> 25 into a blur (video_k +
// 3/8 (video_{k+1} - video_k)). Sampling does not low-pass: content above 12.5 Hz aliases, so
// smooth a jittery 100 Hz stream first (the paper's 3-frame moving average, Sec. 6).
//
// The caller gives the output length, so the result lines up with the other stream (an utterance's
// MFCC frame count is not exactly 4 times its video frame count).
#pragma once

#include <Eigen/Core>

#include <cstdint>

namespace chmm {

constexpr double kVideoFrameRate = 25.0;   // GRID's video, frames per second
constexpr double kAudioFrameRate = 100.0;  // MfccOptions' 10 ms shift

// `out_frames` rows of in.cols() columns, as described above. Throws std::invalid_argument when a
// rate is not positive and finite, out_frames is negative, or `in` has no frames but some are
// asked.
Eigen::MatrixXf ResampleLinear(const Eigen::MatrixXf& in, double in_rate, double out_rate,
                               int64_t out_frames);

// The two conversions the system needs.
Eigen::MatrixXf VideoToAudioRate(const Eigen::MatrixXf& video, int64_t audio_frames);
Eigen::MatrixXf AudioToVideoRate(const Eigen::MatrixXf& audio, int64_t video_frames);

// Output frames whose times fall within the input's span [0, in_frames / in_rate): the length to
// ask for when the other stream's is not known (4 * video frames; ceil(audio frames / 4)).
int64_t ResampledLength(int64_t in_frames, double in_rate, double out_rate);

}  // namespace chmm
