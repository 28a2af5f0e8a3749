// MFCC throughput on real GRID audio, as a multiple of real time (x_realtime = seconds of audio
// processed per second of CPU on one core). Run through bench/run.sh; see docs/benchmarks.md.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <algorithm>
#include <cstdlib>
#include <string>
#include <vector>

#include "chmm-media.h"
#include "chmm/corpus.h"
#include "chmm/mfcc.h"

namespace {

// The first sentences of the test split, decoded once: about 1 minute of speech.
const std::vector<float>& GridAudio() {
  static std::vector<float> audio = [] {
    const chmm::Corpus corpus(chmm::DefaultGridDir(CHMM_DEFAULT_GRID_DIR));
    std::vector<std::string> ids = corpus.ReadList("test.txt");
    if (ids.size() > 20) ids.resize(20);
    std::vector<float> all;
    for (const std::string& id : ids) {
      const std::vector<float> s = chmm::media::DecodeAudio(corpus.MediaPath(id));
      all.insert(all.end(), s.begin(), s.end());
    }
    return all;
  }();
  return audio;
}

void BM_MfccBatch(benchmark::State& state) {
  const std::vector<float>& audio = GridAudio();
  const chmm::MfccOptions opts;
  for (auto _ : state) {
    int64_t frames = 0;
    std::vector<float> out = chmm::ComputeMfcc(opts, audio.data(), audio.size(), &frames);
    benchmark::DoNotOptimize(out.data());
  }
  state.counters["audio_s"] = audio.size() / opts.sample_rate;
  state.counters["x_realtime"] =
      benchmark::Counter(audio.size() / opts.sample_rate, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_MfccBatch)->Unit(benchmark::kMillisecond)->UseRealTime();

// The streaming path in 10 ms buffers, as mfccextract sees a live source.
void BM_MfccStreaming10ms(benchmark::State& state) {
  const std::vector<float>& audio = GridAudio();
  const chmm::MfccOptions opts;
  std::vector<float> out;
  for (auto _ : state) {
    chmm::OnlineMfcc online(opts);
    for (size_t pos = 0; pos < audio.size(); pos += 160) {
      online.AcceptWaveform(audio.data() + pos, std::min<size_t>(160, audio.size() - pos));
      out.clear();
      online.TakeFrames(&out);
    }
    online.InputFinished();
    online.TakeFrames(&out);
    benchmark::DoNotOptimize(out.data());
  }
  state.counters["x_realtime"] =
      benchmark::Counter(audio.size() / opts.sample_rate, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_MfccStreaming10ms)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

int main(int argc, char** argv) {
  try {
    GridAudio();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench-mfcc: %s\n", e.what());
    return 1;
  }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
