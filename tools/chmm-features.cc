// chmm-features IN OUT.htk: the audio of any file GStreamer can play, as HTK MFCC_E_D_A features.
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>

#include "chmm-media.h"
#include "cli.h"
#include "chmm/htk.h"
#include "chmm/mfcc.h"

namespace {

const char kUsage[] =
    "Usage: chmm-features [OPTIONS] IN OUT.htk\n"
    "\n"
    "Decodes the audio of IN (wav, flac, mp3, the audio of mkv/mp4, anything GStreamer plays),\n"
    "resamples it to 16 kHz mono and writes HTK MFCC_E_D_A features (39 per frame, 100 Hz,\n"
    "sample period 100000) to OUT.htk, written to a temporary name and renamed when complete.\n"
    "\n"
    "Options:\n"
    "  --num-ceps N       cepstra c1..cN (NUMCEPS, default 12)\n"
    "  --num-chans N      mel channels (NUMCHANS, default 26)\n"
    "  --no-energy        leave out the log energy term (no _E)\n"
    "  -q, --quiet        print nothing on success\n"
    "  -h, --help         this text\n"
    "\n"
    "Exit status: 0 on success, 1 when IN cannot be decoded or OUT cannot be written, 2 on bad usage.\n";

int Usage(const char* why) {
  std::fprintf(stderr, "chmm-features: %s (try --help)\n", why);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  chmm::MfccOptions opts;
  bool quiet = false;
  std::string in, out;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    } else if (a == "-q" || a == "--quiet") {
      quiet = true;
    } else if (a == "--no-energy") {
      opts.add_energy = false;
    } else if (a == "--num-ceps" || a == "--num-chans") {
      if (i + 1 >= argc) return Usage((a + " needs a value").c_str());
      int v = 0;
      if (!chmm::tools::ParseInt(argv[++i], -1000000, 1000000, &v)) return Usage((a + " needs a whole number").c_str());
      (a == "--num-ceps" ? opts.num_ceps : opts.num_chans) = v;
    } else if (a.size() > 1 && a[0] == '-') {
      return Usage(("unknown option " + a).c_str());
    } else if (in.empty()) {
      in = a;
    } else if (out.empty()) {
      out = a;
    } else {
      return Usage("too many arguments");
    }
  }
  if (in.empty() || out.empty()) return Usage("needs IN and OUT.htk");
  const std::string bad = opts.Validate();
  if (!bad.empty()) return Usage(bad.c_str());

  try {
    const std::vector<float> samples = chmm::media::DecodeAudio(in, static_cast<int>(opts.sample_rate));
    if (samples.empty()) throw std::runtime_error(in + ": the audio stream has no samples");
    chmm::HtkFeatures f;
    f.dim = opts.Dim();
    f.parm_kind = opts.ParmKind();
    f.sample_period = static_cast<int32_t>(opts.shift_ms * 1e4 + 0.5);
    f.data = chmm::ComputeMfcc(opts, samples.data(), samples.size(), &f.frames);
    chmm::WriteHtk(out, f);
    if (!quiet) {
      std::printf("%s: %lld frames of %s (%d values) from %.2f s of audio\n", out.c_str(),
                  static_cast<long long>(f.frames), opts.ParmKindName().c_str(), f.dim,
                  samples.size() / opts.sample_rate);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "chmm-features: %s\n", e.what());
    return 1;
  }
  return 0;
}
