// chmm-appearance: trains the eigenmouth appearance model (Sec. 5, Eq. 12-13) on GRID mouth crops and
// reports what it captures, with the paper's figures (Fig. 8) as PNG images.
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "chmm-media.h"
#include "cli.h"
#include "chmm/appearance.h"
#include "chmm/corpus.h"
#include "chmm/fileutil.h"
#include "chmm/mouth_tracker.h"

namespace {

const char kUsage[] =
    "Usage: chmm-appearance --data DIR --list FILE --out MODEL.app [OPTIONS]\n"
    "\n"
    "Tracks the mouth in every sentence of FILE (a GRID folder of either layout), samples crops\n"
    "evenly through each sentence, trains the per-channel PCA (30 eigenmouths a channel by\n"
    "default) and saves it to MODEL.app with the GRID attribution.\n"
    "\n"
    "Options:\n"
    "  --per-sentence N   crops sampled from each training sentence (default 3)\n"
    "  --limit N          use only the first N sentences of FILE\n"
    "  --eval FILE        also measure on every frame of these sentences: variance preserved by the\n"
    "                     90 coefficients, reconstruction PSNR, and how the leading coefficients\n"
    "                     follow the crop's brightness and the lip opening\n"
    "  --eval-limit N     use only the first N sentences of the --eval list\n"
    "  --images DIR       write mean.png, eigenmouths-{r,g,b}.png (Fig. 8) and reconstructions.png\n"
    "  --json OUT         write the figures as JSON\n"
    "  --coeffs N         eigenmouths a channel in the visual feature (default 30)\n"
    "  -h, --help         this text\n";

int Usage(const std::string& why) {
  std::fprintf(stderr, "chmm-appearance: %s (try --help)\n", why.c_str());
  return 2;
}

struct Crop {
  std::vector<uint8_t> rgb;
  double brightness = 0.0;  // mean luminance of the crop
  double opening = 0.0;     // inner-lip gap / mouth width, from the landmarks
};

// Every frame's crop of one sentence (frames where the mouth was not found are skipped, counted).
std::vector<Crop> TrackSentence(const std::string& path, const chmm::CropSpec& spec, int64_t* missed) {
  chmm::MouthTracker tracker;
  std::vector<Crop> crops;
  chmm::media::ForEachVideoFrame(path, [&](const chmm::media::VideoFrame& f) {
    const chmm::MouthObservation obs =
        tracker.Track(chmm::ImageView::Rgb(f.rgb.data(), f.width, f.height, f.width * 3), f.pts_ns);
    if (!obs.found) {
      ++*missed;
      return true;
    }
    Crop c;
    c.rgb = chmm::ExtractMouthCrop(f.rgb.data(), f.width, f.height, f.width * 3, obs, spec);
    double y = 0.0;
    for (size_t i = 0; i + 2 < c.rgb.size(); i += 3) {
      y += 0.299 * c.rgb[i] + 0.587 * c.rgb[i + 1] + 0.114 * c.rgb[i + 2];
    }
    c.brightness = y / (c.rgb.size() / 3);
    c.opening = obs.opening;
    crops.push_back(std::move(c));
    return true;
  });
  return crops;
}

// A JSON string literal.
std::string JsonString(const std::string& s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += static_cast<char>(c);
    } else if (c < 0x20) {
      char esc[8];
      std::snprintf(esc, sizeof esc, "\\u%04x", c);
      out += esc;
    } else {
      out += static_cast<char>(c);
    }
  }
  return out + "\"";
}

double Correlation(const std::vector<double>& a, const std::vector<double>& b) {
  const size_t n = a.size();
  if (n < 2) return 0.0;
  double ma = 0, mb = 0;
  for (size_t i = 0; i < n; ++i) ma += a[i], mb += b[i];
  ma /= n, mb /= n;
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < n; ++i) {
    sab += (a[i] - ma) * (b[i] - mb), saa += (a[i] - ma) * (a[i] - ma), sbb += (b[i] - mb) * (b[i] - mb);
  }
  return saa > 0 && sbb > 0 ? sab / std::sqrt(saa * sbb) : 0.0;
}

void WritePng(const std::string& path, const cv::Mat& rgb) {
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  const std::string tmp = path + ".tmp.png";
  if (!cv::imwrite(tmp, bgr)) throw std::runtime_error(path + ": cannot write the PNG");
  std::filesystem::rename(tmp, path);
}

cv::Mat CropMat(const uint8_t* rgb, const chmm::AppearanceModel& m) {
  return cv::Mat(m.Height(), m.Width(), CV_8UC3, const_cast<uint8_t*>(rgb)).clone();
}

// Fig. 8: the first eigenmouths of one channel, each stretched to 0..255, 6 a row, 2x enlarged.
cv::Mat EigenmouthGrid(const chmm::AppearanceModel& m, int channel, int count) {
  const int cols = 6, rows = (count + cols - 1) / cols, w = m.Width(), h = m.Height();
  cv::Mat grid(rows * (h + 2), cols * (w + 2), CV_8UC3, cv::Scalar(255, 255, 255));
  const Eigen::MatrixXf& basis = m.Channel(channel).basis;
  for (int i = 0; i < count && i < basis.cols(); ++i) {
    const Eigen::VectorXf v = basis.col(i);
    const float lo = v.minCoeff(), hi = v.maxCoeff();
    cv::Mat tile(h, w, CV_8UC3);
    for (int p = 0; p < w * h; ++p) {
      const auto g = static_cast<uint8_t>(std::lround(255.0 * (v[p] - lo) / std::max(1e-12f, hi - lo)));
      tile.at<cv::Vec3b>(p / w, p % w) = cv::Vec3b(g, g, g);
    }
    tile.copyTo(grid(cv::Rect((i % cols) * (w + 2) + 1, (i / cols) * (h + 2) + 1, w, h)));
  }
  cv::Mat big;
  cv::resize(grid, big, cv::Size(), 2.0, 2.0, cv::INTER_NEAREST);
  return big;
}

}  // namespace

int main(int argc, char** argv) {
  std::string data, list, out, eval, images, json;
  int per_sentence = 3, limit = 0, eval_limit = 0, coeffs = 30;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](std::string* s) {
      if (i + 1 >= argc) return false;
      *s = argv[++i];
      return true;
    };
    auto number = [&](int* v) {
      std::string s;
      return value(&s) && chmm::tools::ParseInt(s.c_str(), 0, 1000000, v);
    };
    bool ok = true;
    if (a == "-h" || a == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    } else if (a == "--data") ok = value(&data);
    else if (a == "--list") ok = value(&list);
    else if (a == "--out") ok = value(&out);
    else if (a == "--eval") ok = value(&eval);
    else if (a == "--images") ok = value(&images);
    else if (a == "--json") ok = value(&json);
    else if (a == "--per-sentence") ok = number(&per_sentence) && per_sentence > 0;
    else if (a == "--limit") ok = number(&limit);
    else if (a == "--eval-limit") ok = number(&eval_limit);
    else if (a == "--coeffs") ok = number(&coeffs) && coeffs > 0;
    else return Usage("unknown argument " + a);
    if (!ok) return Usage(a + " needs a valid value");
  }
  if (data.empty() || list.empty() || out.empty()) return Usage("needs --data, --list and --out");

  try {
    const chmm::Corpus corpus(data);
    std::vector<std::string> ids = corpus.ReadList(list);
    if (limit > 0 && static_cast<int>(ids.size()) > limit) ids.resize(limit);
    if (ids.empty()) throw std::runtime_error(list + ": no sentences");
    const chmm::CropSpec spec;

    // Training crops: per_sentence frames spread evenly through each sentence.
    chmm::AppearanceTrainerOptions topts;
    topts.num_coeffs = coeffs;
    chmm::AppearanceTrainer trainer(spec.width, spec.height);
    int64_t missed = 0, seen = 0;
    for (size_t s = 0; s < ids.size(); ++s) {
      const std::vector<Crop> crops = TrackSentence(corpus.MediaPath(ids[s]), spec, &missed);
      seen += static_cast<int64_t>(crops.size());
      for (int k = 0; k < per_sentence && !crops.empty(); ++k) {
        trainer.AcceptCrop(crops[(2 * k + 1) * crops.size() / (2 * per_sentence)].rgb.data());
      }
      // A progress line: redrawn on a terminal, every 50 sentences otherwise.
      if (isatty(2)) {
        std::fprintf(stderr, "\rtracking %zu/%zu sentences", s + 1, ids.size());
        if (s + 1 == ids.size()) std::fprintf(stderr, "\n");
      } else if ((s + 1) % 50 == 0 || s + 1 == ids.size()) {
        std::fprintf(stderr, "tracking %zu/%zu sentences\n", s + 1, ids.size());
      }
    }
    chmm::AppearanceModel model = trainer.Train(topts);
    model.set_attribution(chmm::kGridAttribution);
    model.Save(out);
    std::printf("%s: %lld training crops of %dx%d from %zu sentences (%lld frames without a mouth of %lld)\n",
                out.c_str(), static_cast<long long>(model.NumTrainCrops()), model.Width(), model.Height(),
                ids.size(), static_cast<long long>(missed), static_cast<long long>(seen + missed));
    std::printf("training variance preserved by %d eigenmouths: R %.4f  G %.4f  B %.4f  all %.4f\n", coeffs,
                model.VariancePreserved(0), model.VariancePreserved(1), model.VariancePreserved(2),
                model.VariancePreserved());

    std::string js = "{\"model\": " + JsonString(out) + ", \"training_crops\": " + std::to_string(model.NumTrainCrops()) +
                     ", \"crop\": [" + std::to_string(model.Width()) + ", " + std::to_string(model.Height()) + "]";
    char buf[256];
    std::snprintf(buf, sizeof buf, ", \"training_variance_preserved\": %.6f", model.VariancePreserved());
    js += buf;

    std::vector<Crop> held_out;
    if (!eval.empty()) {
      std::vector<std::string> eids = corpus.ReadList(eval);
      if (eval_limit > 0 && static_cast<int>(eids.size()) > eval_limit) eids.resize(eval_limit);
      int64_t emissed = 0;
      for (const std::string& id : eids) {
        std::vector<Crop> c = TrackSentence(corpus.MediaPath(id), spec, &emissed);
        held_out.insert(held_out.end(), std::make_move_iterator(c.begin()), std::make_move_iterator(c.end()));
      }
      if (held_out.empty()) throw std::runtime_error(eval + ": no mouth found in any frame");
      // Variance preserved on unseen crops: 1 - residual energy / energy about the training mean.
      const int n = static_cast<int>(held_out.size()), size = model.CropSize();
      chmm::CropMatrix m(n, size);
      for (int i = 0; i < n; ++i) {
        for (int j = 0; j < size; ++j) m(i, j) = held_out[i].rgb[j];
      }
      const Eigen::MatrixXf feat = model.Project(m);
      const double vp = model.VariancePreservedOn(m);
      const double psnr = model.ReconstructionPsnr(m);
      std::printf("held-out (%s, %zu sentences, %d crops, %lld frames without a mouth): variance preserved %.4f, PSNR %.2f dB\n",
                  eval.c_str(), eids.size(), n, static_cast<long long>(emissed), vp, psnr);
      std::snprintf(buf, sizeof buf, ", \"appearance\": {\"variance_preserved\": %.6f, \"psnr_db\": %.3f}", vp, psnr);
      js += buf;
      // What the leading coefficients follow: the crop's brightness, or the lip opening.
      std::vector<double> bright(n), open(n);
      for (int i = 0; i < n; ++i) bright[i] = held_out[i].brightness, open[i] = held_out[i].opening;
      js += ", \"leading_coefficients\": [";
      std::printf("coefficient   r(brightness)   r(lip opening)\n");
      const char* names = "RGB";
      bool first = true;
      for (int c = 0; c < 3; ++c) {
        for (int k = 0; k < 3; ++k) {
          std::vector<double> v(n);
          for (int i = 0; i < n; ++i) v[i] = feat(i, c * coeffs + k);
          const double rb = Correlation(v, bright), ro = Correlation(v, open);
          std::printf("%c%d            %+.3f          %+.3f\n", names[c], k + 1, rb, ro);
          std::snprintf(buf, sizeof buf, "%s{\"coefficient\": \"%c%d\", \"r_brightness\": %.4f, \"r_opening\": %.4f}",
                        first ? "" : ", ", names[c], k + 1, rb, ro);
          js += buf;
          first = false;
        }
      }
      js += "]";
    }
    js += ", \"attribution\": " + JsonString(chmm::kGridAttribution) + "}\n";

    if (!images.empty()) {
      std::filesystem::create_directories(images);
      std::vector<uint8_t> mean(model.CropSize());
      model.Expand(Eigen::VectorXf::Zero(model.FeatureDim()), nullptr, mean.data());
      cv::Mat big;
      cv::resize(CropMat(mean.data(), model), big, cv::Size(), 4.0, 4.0, cv::INTER_NEAREST);
      WritePng(images + "/mean.png", big);
      const char* tags[] = {"r", "g", "b"};
      for (int c = 0; c < 3; ++c) {
        WritePng(images + "/eigenmouths-" + tags[c] + ".png", EigenmouthGrid(model, c, std::min(30, coeffs)));
      }
      if (!held_out.empty()) {
        // Originals (top) over their 90-coefficient reconstructions (bottom), 8 crops spread out.
        const int k = 8, w = model.Width(), h = model.Height();
        cv::Mat sheet(2 * h, k * w, CV_8UC3);
        std::vector<uint8_t> rec(model.CropSize());
        for (int i = 0; i < k; ++i) {
          const Crop& c = held_out[(2 * i + 1) * held_out.size() / (2 * k)];
          model.Expand(model.Project(c.rgb.data()), nullptr, rec.data());
          CropMat(c.rgb.data(), model).copyTo(sheet(cv::Rect(i * w, 0, w, h)));
          CropMat(rec.data(), model).copyTo(sheet(cv::Rect(i * w, h, w, h)));
        }
        cv::resize(sheet, big, cv::Size(), 3.0, 3.0, cv::INTER_NEAREST);
        WritePng(images + "/reconstructions.png", big);
      }
      std::printf("images in %s/\n", images.c_str());
    }
    if (!json.empty()) chmm::WriteFileAtomic(json, js);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "chmm-appearance: %s\n", e.what());
    return 1;
  }
  return 0;
}
