// chmm-convert: speech in, visual parameters and timed phonemes and visemes out (Fig. 6 as a
// command). Any file GStreamer decodes; the input is converted segment by segment as chmmconvert
// does, or in one piece with a known transcript.
#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

#include "chmm-media.h"
#include "chmm/bundle.h"
#include "chmm/fileutil.h"
#include "chmm/htk.h"
#include "chmm/mfcc.h"
#include "chmm/recognizer.h"
#include "chmm/resample.h"
#include "chmm/stream_converter.h"
#include "chmm/units.h"
#include "cli.h"

namespace {

const char kUsage[] =
    "Usage: chmm-convert --bundle BUNDLE --audio FILE [OUTPUTS] [OPTIONS]\n"
    "\n"
    "Recognises the speech of FILE (any audio or video file GStreamer decodes) and converts it\n"
    "into visual parameters with a system of BUNDLE (the paper's EM-based A/V conversion).\n"
    "\n"
    "Outputs (at least one):\n"
    "  --visual OUT.htk       the visual parameters, an HTK USER file (100 Hz, or --rate 25)\n"
    "  --timings OUT.json     the phonemes and visemes with their times in seconds\n"
    "  --phones-tsv OUT.tsv   the phonemes, 'start<TAB>end<TAB>label' a line (Audacity labels)\n"
    "  --visemes-tsv OUT.tsv  the visemes, the same format\n"
    "\n"
    "Options:\n"
    "  --system NAME          default ph-vi-chmm\n"
    "  --text \"WORDS\"         the known transcript: force-aligned instead of recognised\n"
    "  --grammar G            phone-loop (default) or grid-words\n"
    "  --rate R               100 (default) or 25 frames a second for --visual\n"
    "  --merge-visual         convert with one Gaussian a visual state (see docs/results.md)\n"
    "  --max-iterations N     conversion EM iterations at most (default 10)\n"
    "  --tolerance X          relative change that ends the conversion (default 1e-3)\n"
    "  --max-segment S        seconds of speech converted at once at most (default 8)\n";

int Usage(const std::string& why) {
  std::fprintf(stderr, "chmm-convert: %s\n(chmm-convert --help for usage)\n", why.c_str());
  return 2;
}

struct Args {
  std::string bundle, audio, visual, timings, phones_tsv, visemes_tsv, system = "ph-vi-chmm";
  std::string text;
  bool have_text = false;
  bool merge_visual = false;
  int rate = 100;
  chmm::StreamConverterOptions conv;
};

int Run(const Args& a) {
  using namespace chmm;
  const Bundle bundle = LoadBundle(a.bundle);
  AvModel system = bundle.System(a.system);
  if (a.merge_visual) MergeAvMixtures(&system, Feature::kVisual);
  const Dictionary dict = bundle.Pronunciations();
  const Recognizer recognizer(bundle.recognition, bundle.Bigram(), dict, a.conv.recognizer);

  const std::vector<float> pcm = media::DecodeAudio(a.audio, 16000);
  int64_t frames = 0;
  const std::vector<float> mfcc = ComputeMfcc(MfccOptions(), pcm.data(), pcm.size(), &frames);
  if (frames < 1) {
    throw std::runtime_error(a.audio + ": " + std::to_string(pcm.size()) +
                             " samples, too short for one 25 ms frame");
  }
  const int dim = bundle.recognition.audio_dim;
  const Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>
      audio(mfcc.data(), frames, dim);

  std::vector<SegmentResult> segs;
  if (a.have_text) {
    const std::vector<PhonemeId> labels = recognizer.LabelsFromText(a.text);
    segs.push_back(ConvertUtterance(system, recognizer, audio, a.conv, &labels));
  } else {
    StreamConverter sc(system, recognizer, a.conv);
    sc.Push(mfcc.data(), static_cast<int>(frames));
    sc.Finish();
    segs = sc.Take();
  }
  // The segments joined, their frames counted from the start of the file.
  Eigen::MatrixXf visual(frames, system.visual_dim);
  std::vector<TimedUnit> phones, visemes;
  double objective = 0.0;
  for (const SegmentResult& s : segs) {
    visual.middleRows(s.start, s.visual.rows()) = s.visual;
    for (TimedUnit u : s.phones)
      phones.push_back({u.unit, u.start + int(s.start), u.end + int(s.start)});
    for (TimedUnit u : s.visemes)
      visemes.push_back({u.unit, u.start + int(s.start), u.end + int(s.start)});
    objective += s.log_likelihood * static_cast<double>(s.visual.rows());
  }
  visemes = MergeRuns(visemes);

  if (!a.visual.empty()) {
    HtkFeatures f;
    f.dim = system.visual_dim;
    f.parm_kind = ParmKindFromName("USER");
    // 25 Hz: video frame k is frame 4k (resample.h), for every video frame the audio spans.
    const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm =
        a.rate == 25
            ? AudioToVideoRate(visual, ResampledLength(frames, kAudioFrameRate, kVideoFrameRate))
            : visual;
    f.sample_period = a.rate == 25 ? 400000 : 100000;
    f.frames = rm.rows();
    f.data.assign(rm.data(), rm.data() + rm.size());
    WriteHtk(a.visual, f);
  }
  if (!a.timings.empty()) WriteFileAtomic(a.timings, TimingsJson(phones, visemes) + "\n");
  if (!a.phones_tsv.empty()) WriteFileAtomic(a.phones_tsv, TimingsTsv(phones, false));
  if (!a.visemes_tsv.empty()) WriteFileAtomic(a.visemes_tsv, TimingsTsv(visemes, true));

  std::string said;
  for (const TimedUnit& u : phones) {
    if (u.unit != SilPhoneme()) said += (said.empty() ? "" : " ") + Phonemes()[u.unit];
  }
  std::fprintf(stderr, "%s: %.2f s, %zu segment(s), %s, log-likelihood %.2f a frame\n  %s\n",
               a.audio.c_str(), frames / 100.0, segs.size(), system.name.c_str(),
               objective / static_cast<double>(frames), said.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "-h" || arg == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (arg == "--merge-visual") {
      a.merge_visual = true;
      continue;
    }
    if (i + 1 >= argc) return Usage(arg + " needs a value");
    const char* v = argv[++i];
    double seconds = 0.0;
    try {
      if (arg == "--bundle")
        a.bundle = v;
      else if (arg == "--audio")
        a.audio = v;
      else if (arg == "--visual")
        a.visual = v;
      else if (arg == "--timings")
        a.timings = v;
      else if (arg == "--phones-tsv")
        a.phones_tsv = v;
      else if (arg == "--visemes-tsv")
        a.visemes_tsv = v;
      else if (arg == "--system")
        a.system = v;
      else if (arg == "--text")
        a.text = v, a.have_text = true;
      else if (arg == "--max-iterations")
        a.conv.conversion.max_iterations = chmm::tools::IntOption(arg, v, 0, 1000);
      else if (arg == "--tolerance")
        a.conv.conversion.tolerance = chmm::tools::DoubleOption(arg, v, 0.0, 1.0);
      else if (arg == "--rate") {
        a.rate = chmm::tools::IntOption(arg, v, 25, 100);
        if (a.rate != 25 && a.rate != 100) return Usage("--rate is 25 or 100");
      } else if (arg == "--max-segment") {
        seconds = chmm::tools::DoubleOption(arg, v, 2.0, 3600.0);
        a.conv.max_segment = static_cast<int>(seconds * 100.0);
      } else if (arg == "--grammar") {
        a.conv.recognizer.grammar = chmm::tools::GrammarOption(v);
      } else {
        return Usage("unknown option " + arg);
      }
    } catch (const std::exception& e) {
      return Usage(e.what());
    }
  }
  if (a.bundle.empty() || a.audio.empty()) return Usage("--bundle and --audio are required");
  if (a.visual.empty() && a.timings.empty() && a.phones_tsv.empty() && a.visemes_tsv.empty()) {
    return Usage("name at least one output (--visual, --timings, --phones-tsv, --visemes-tsv)");
  }
  try {
    return Run(a);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "chmm-convert: %s\n", e.what());
    return 1;
  }
}
