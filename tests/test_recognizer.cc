// The recognition pass, the stream converter and the evaluation measures, on synthetic data from
// known models: the recogniser returns the generating phonemes and their boundaries, the word
// grammar and forced alignment constrain it, the stream is cut inside pauses and loses no frame,
// and AMSE/ACC match their definitions (Eq. 20-21).
#include <gtest/gtest.h>

#include <Eigen/Core>

#include <cmath>
#include <random>
#include <vector>

#include "chmm/av_model.h"
#include "chmm/evaluation.h"
#include "chmm/recognizer.h"
#include "chmm/stream_converter.h"
#include "chmm/units.h"

namespace chmm {
namespace {

constexpr int kS = 3;
constexpr int kVisDim = 4;

// Class k of any chain gets a mean drawn once from a fixed seed; unit variance.
Eigen::MatrixXd ClassMean(int k, int dim, int salt) {
  std::mt19937 rng(1000 * salt + k);
  std::normal_distribution<double> n(0.0, 3.0);
  Eigen::MatrixXd m(1, dim);
  for (int d = 0; d < dim; ++d) m(0, d) = n(rng);
  return m;
}

void SetMeans(AvModel* m) {
  for (ChainParams& c : m->chains) {
    for (StreamParams& s : c.streams) {
      for (size_t k = 0; k < s.gmms.size(); ++k) {
        const int dim = s.gmms[k].Dim();
        Eigen::MatrixXd mean(1, dim);
        const int salt = c.units == UnitSet::kViseme ? 2 : 1;
        if (s.feature == Feature::kJoint) {
          mean << ClassMean(static_cast<int>(k), m->audio_dim, 1),
              ClassMean(static_cast<int>(k), m->visual_dim, 3);
        } else {
          mean = ClassMean(static_cast<int>(k), dim, s.feature == Feature::kAudio ? 1 : salt + 2);
        }
        s.gmms[k] = DiagGmm(Eigen::VectorXd::Ones(1), mean, Eigen::MatrixXd::Ones(1, dim));
      }
    }
  }
}

AvModel RecognitionModel() {
  AvModel m = AvModel::Create("recognition", Structure::kHmm, UnitSet::kPhoneme, kS, 39, kVisDim,
                              Feature::kAudio);
  SetMeans(&m);
  return m;
}

// Audio for phonemes held `hold` frames a state, drawn around the recognition model's means.
Eigen::MatrixXf Audio(const std::vector<PhonemeId>& phones, const std::vector<int>& hold,
                      std::vector<int>* starts, int seed = 7) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> noise(0.0f, 1.0f);
  int frames = 0;
  for (size_t i = 0; i < phones.size(); ++i) frames += kS * hold[i];
  Eigen::MatrixXf a(frames, 39);
  int t = 0;
  for (size_t i = 0; i < phones.size(); ++i) {
    if (starts) starts->push_back(t);
    for (int s = 0; s < kS; ++s) {
      const Eigen::MatrixXd mean = ClassMean(phones[i] * kS + s, 39, 1);
      for (int h = 0; h < hold[i]; ++h, ++t) {
        for (int d = 0; d < 39; ++d) a(t, d) = static_cast<float>(mean(0, d)) + noise(rng);
      }
    }
  }
  if (starts) starts->push_back(t);
  return a;
}

std::vector<PhonemeId> Ids(const std::vector<std::string>& names) {
  std::vector<PhonemeId> out;
  for (const std::string& n : names) out.push_back(PhonemeIndex(n));
  return out;
}

Dictionary GridDictionary() {
  return Dictionary::Parse(
      "bin B IH N\nlay L EY\nplace P L EY S\nset S EH T\nblue B L UW\ngreen G R IY N\n"
      "red R EH D\nwhite W AY T\nat AE T\nby B AY\nin IH N\nwith W IH DH\na AH\na(2) EY\n"
      "b B IY\nc S IY\nd D IY\ne IY\nf EH F\ng JH IY\nh EY CH\ni AY\nj JH EY\nk K EY\n"
      "l EH L\nm EH M\nn EH N\no OW\np P IY\nq K Y UW\nr AA R\ns EH S\nt T IY\nu Y UW\n"
      "v V IY\nx EH K S\ny W AY\nz Z IY\nzero Z IH R OW\none W AH N\ntwo T UW\nthree TH R IY\n"
      "four F AO R\nfive F AY V\nsix S IH K S\nseven S EH V AH N\neight EY T\nnine N AY N\n"
      "again AH G EH N\nnow N AW\nplease P L IY Z\nsoon S UW N\n",
      "grid-dict");
}

TEST(PhoneBigram, CountsRoundTripAndRefusals) {
  PhoneBigram b;
  b.Add(Ids({"SIL", "B", "IH", "N", "SIL"}));
  EXPECT_EQ(b.Count(PhonemeIndex("B"), PhonemeIndex("IH")), 1.0);
  EXPECT_EQ(b.Count(SilPhoneme(), SilPhoneme()), 2.0);  // the bracketing SILs
  EXPECT_GT(b.LogProb(PhonemeIndex("B"), PhonemeIndex("IH")),
            b.LogProb(PhonemeIndex("B"), PhonemeIndex("AA")));
  double total = 0.0;
  for (int q = 0; q < NumPhonemes(); ++q) total += std::exp(b.LogProb(PhonemeIndex("B"), q));
  EXPECT_NEAR(total, 1.0, 1e-12);
  const PhoneBigram c = PhoneBigram::Parse(b.ToText(), "t");
  EXPECT_EQ(c.ToText(), b.ToText());
  EXPECT_THROW(PhoneBigram::Parse("", "t"), std::runtime_error);
  EXPECT_THROW(PhoneBigram::Parse("chmm-phone-bigram 1\nB IH 1\n", "t"), std::runtime_error);
  EXPECT_THROW(PhoneBigram::Parse("chmm-phone-bigram 1\nB XX 1\nend\n", "t"), std::runtime_error);
  EXPECT_THROW(PhoneBigram::Parse("chmm-phone-bigram 1\nB IH nan\nend\n", "t"), std::runtime_error);
  EXPECT_THROW(PhoneBigram::Parse("chmm-phone-bigram 2\nend\n", "t"), std::runtime_error);
}

TEST(PhoneErrors, Levenshtein) {
  const auto r = Ids({"SIL", "B", "IH", "N", "SIL"});
  EXPECT_EQ(PhoneErrors(r, r).Rate(), 0.0);
  const ErrorCounts e = PhoneErrors(r, Ids({"B", "EH", "N", "N", "SIL"}));
  EXPECT_EQ(e.reference, 3);
  EXPECT_EQ(e.substitutions, 1);
  EXPECT_EQ(e.insertions, 1);
  EXPECT_EQ(e.deletions, 0);
  EXPECT_EQ(PhoneErrors(r, Ids({"SIL"})).deletions, 3);
}

TEST(Recognizer, PhoneLoopRecoversTheGeneratingPhonemes) {
  const AvModel rm = RecognitionModel();
  const auto phones = Ids({"SIL", "B", "IH", "N", "B", "L", "UW", "SIL"});
  std::vector<int> starts;
  const Eigen::MatrixXf audio = Audio(phones, {5, 2, 3, 2, 1, 4, 3, 6}, &starts);
  const Recognizer rec(rm, PhoneBigram(), Dictionary());
  const Recognition r = rec.Recognize(audio);
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.Labels(), phones);
  ASSERT_EQ(r.phones.size(), phones.size());
  for (size_t i = 0; i < phones.size(); ++i) {
    EXPECT_EQ(r.phones[i].start, starts[i]) << i;
    EXPECT_EQ(r.phones[i].end, starts[i + 1]) << i;
  }
  EXPECT_EQ(r.states.size(), static_cast<size_t>(audio.rows()));
  EXPECT_LE(r.log_likelihood, 0.0 + 1e9);
  // A narrow beam gives the same answer on unambiguous audio.
  RecognizerOptions o;
  o.beam = 50.0;
  EXPECT_EQ(Recognizer(rm, PhoneBigram(), Dictionary(), o).Recognize(audio).Labels(), phones);
}

TEST(Recognizer, BigramDecidesBetweenLookalikes) {
  // Two phonemes with the same audio means: only the bigram can tell them apart.
  AvModel rm = RecognitionModel();
  const int b = PhonemeIndex("B"), p = PhonemeIndex("P");
  for (int s = 0; s < kS; ++s)
    rm.chains[0].streams[0].gmms[p * kS + s] = rm.chains[0].streams[0].gmms[b * kS + s];
  PhoneBigram lm;
  for (int i = 0; i < 20; ++i) lm.Add(Ids({"SIL", "P", "L", "IY", "Z", "SIL"}));
  const Eigen::MatrixXf audio =
      Audio(Ids({"SIL", "B", "L", "IY", "Z", "SIL"}), {4, 3, 3, 3, 3, 4}, nullptr);
  const Recognition r = Recognizer(rm, lm, Dictionary()).Recognize(audio);
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.Labels(), Ids({"SIL", "P", "L", "IY", "Z", "SIL"}));
}

TEST(Recognizer, GridGrammarAndForcedAlignment) {
  const AvModel rm = RecognitionModel();
  const Dictionary dict = GridDictionary();
  RecognizerOptions o;
  o.grammar = RecognizerOptions::Grammar::kGridWords;
  const Recognizer grid(rm, PhoneBigram(), dict, o);
  // "bin blue at a two now" without pauses between words.
  const auto phones =
      Ids({"SIL", "B", "IH", "N", "B", "L", "UW", "AE", "T", "EY", "T", "UW", "N", "AW", "SIL"});
  std::vector<int> hold(phones.size(), 2);
  std::vector<int> starts;
  const Eigen::MatrixXf audio = Audio(phones, hold, &starts);
  const Recognition r = grid.Recognize(audio);
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.Labels(), phones);

  const Recognizer plain(rm, PhoneBigram(), dict);
  const auto labels = plain.LabelsFromText("Bin blue at A two now.");
  EXPECT_EQ(labels, Ids({"SIL", "B",   "IH", "N",   "SIL", "B",  "L",   "UW", "SIL", "AE",
                         "T",   "SIL", "AH", "SIL", "T",   "UW", "SIL", "N",  "AW",  "SIL"}));
  EXPECT_THROW(plain.LabelsFromText("bin zebra"), std::runtime_error);
  EXPECT_THROW(plain.LabelsFromText(" . "), std::runtime_error);
  // Forced alignment skips the pauses the speaker did not make and finds the boundaries.
  std::vector<PhonemeId> text = labels;
  text[12] = PhonemeIndex("EY");  // the letter name, as spoken
  const Recognition f = plain.Align(audio, text);
  ASSERT_TRUE(f.ok);
  EXPECT_EQ(f.Labels(), phones);
  for (size_t i = 0; i < phones.size(); ++i) EXPECT_EQ(f.phones[i].start, starts[i]);
  // Too short for the transcript: no path, not a crash.
  EXPECT_FALSE(plain.Align(audio.topRows(10), text).ok);
  // Bad input.
  EXPECT_THROW(plain.Recognize(Eigen::MatrixXf::Zero(10, 12)), std::invalid_argument);
  Eigen::MatrixXf bad = audio;
  bad(3, 3) = std::nanf("");
  EXPECT_THROW(plain.Recognize(bad), std::invalid_argument);
  // A grammar whose words the dictionary lacks is refused when the recogniser is made.
  EXPECT_THROW(Recognizer(rm, PhoneBigram(), Dictionary::Parse("bin B IH N\n", "d"), o),
               std::runtime_error);
}

TEST(Timings, JsonAndTsv) {
  const std::vector<TimedUnit> phones = {
      {SilPhoneme(), 0, 10}, {PhonemeIndex("B"), 10, 14}, {PhonemeIndex("P"), 14, 20}};
  const std::vector<TimedUnit> vis = VisemesOfPhones(phones);
  ASSERT_EQ(vis.size(), 2u);  // B and P share the bilabial viseme
  EXPECT_EQ(vis[1].start, 10);
  EXPECT_EQ(vis[1].end, 20);
  EXPECT_EQ(TimingsTsv(phones, false, 1.0), "1.00\t1.10\tSIL\n1.10\t1.14\tB\n1.14\t1.20\tP\n");
  const std::string j = TimingsJson(phones, vis);
  EXPECT_NE(j.find("{\"label\": \"B\", \"start\": 0.10, \"end\": 0.14}"), std::string::npos) << j;
  EXPECT_NE(j.find("\"visemes\": [{\"label\": \"" + Visemes()[VisemeOf(SilPhoneme())]),
            std::string::npos)
      << j;
  EXPECT_EQ(RunsOf({1, 1, 2, 2, 2, 1}).size(), 3u);
}

AvModel System(const std::string& name) {
  AvModel m = AvModel::CreateSystem(FindSystem(name), kS, 39, kVisDim);
  SetMeans(&m);
  return m;
}

// A long stream: sentences separated by pauses of 30 frames.
Eigen::MatrixXf LongStream(int sentences, std::vector<int>* pause_mids) {
  std::vector<PhonemeId> phones;
  std::vector<int> hold;
  const auto words = Ids({"B", "IH", "N", "B", "L", "UW", "AE", "T", "EY", "T", "UW", "N", "AW"});
  for (int s = 0; s < sentences; ++s) {
    phones.push_back(SilPhoneme());
    hold.push_back(10);
    for (size_t i = 0; i < words.size(); ++i) {
      phones.push_back(words[(i + s) % words.size()]);
      hold.push_back(2 + static_cast<int>((i + s) % 3));
    }
  }
  phones.push_back(SilPhoneme());
  hold.push_back(10);
  std::vector<int> starts;
  const Eigen::MatrixXf a = Audio(phones, hold, &starts, 11);
  for (size_t i = 0; i + 1 < phones.size(); ++i) {
    if (phones[i] == SilPhoneme()) pause_mids->push_back((starts[i] + starts[i + 1]) / 2);
  }
  return a;
}

TEST(StreamConverter, CutsInsidePausesAndKeepsEveryFrame) {
  const AvModel rm = RecognitionModel();
  const Recognizer rec(rm, PhoneBigram(), Dictionary());
  const AvModel sys = System("ph-vi-chmm");
  std::vector<int> mids;
  const Eigen::MatrixXf audio = LongStream(12, &mids);
  StreamConverterOptions o;
  o.max_segment = 300;
  o.min_segment = 60;
  o.min_pause = 15;
  o.conversion.max_iterations = 3;
  StreamConverter sc(sys, rec, o);
  EXPECT_EQ(sc.latency_frames(), 299);
  // Fed in odd pieces.
  const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm_audio = audio;
  int fed = 0;
  for (int piece = 1; fed < audio.rows(); piece = piece * 3 % 97 + 1) {
    const int n = std::min<int>(piece, static_cast<int>(audio.rows()) - fed);
    sc.Push(rm_audio.data() + static_cast<int64_t>(fed) * 39, n);
    fed += n;
    EXPECT_LT(sc.buffered(), o.max_segment);
  }
  sc.Finish();
  const std::vector<SegmentResult> segs = sc.Take();
  ASSERT_GE(segs.size(), 3u);
  int64_t next = 0;
  for (size_t i = 0; i < segs.size(); ++i) {
    const SegmentResult& s = segs[i];
    EXPECT_EQ(s.start, next);
    EXPECT_EQ(s.visual.cols(), kVisDim);
    EXPECT_EQ(s.viseme_posteriors.rows(), s.visual.rows());
    for (Eigen::Index t = 0; t < s.viseme_posteriors.rows(); ++t) {
      ASSERT_NEAR(s.viseme_posteriors.row(t).sum(), 1.0, 1e-4);
    }
    EXPECT_LE(s.visual.rows(), o.max_segment);
    next = s.end();
    if (i + 1 < segs.size()) {
      // Every cut is inside a pause: within its 30 frames of silence.
      int nearest = 1 << 30;
      for (int m : mids) nearest = std::min<int>(nearest, std::abs(m - static_cast<int>(next)));
      EXPECT_LE(nearest, 15) << "cut at " << next;
      EXPECT_EQ(s.phones.back().unit, SilPhoneme());
    }
    ASSERT_FALSE(s.objective.empty());
    for (size_t k = 1; k < s.objective.size(); ++k) {
      EXPECT_GE(s.objective[k], s.objective[k - 1] - 1e-6 * std::abs(s.objective[k - 1]));
    }
  }
  EXPECT_EQ(next, audio.rows());
  // Reset starts the numbering again; NaN is refused with nothing kept.
  sc.Reset();
  EXPECT_EQ(sc.frames_in(), 0);
  Eigen::Matrix<float, 1, 39> bad = Eigen::Matrix<float, 1, 39>::Zero();
  bad(5) = INFINITY;
  EXPECT_THROW(sc.Push(bad.data(), 1), std::invalid_argument);
  EXPECT_EQ(sc.frames_in(), 0);
}

TEST(StreamConverter, TinyInputAndViterbiBaseline) {
  const AvModel rm = RecognitionModel();
  const Recognizer rec(rm, PhoneBigram(), Dictionary());
  const AvModel sys = System("ph-chmm");
  StreamConverterOptions o;
  // One frame: padded for the recogniser, one frame out.
  const SegmentResult one =
      ConvertUtterance(sys, rec, Audio(Ids({"SIL"}), {1}, nullptr).topRows(1), o);
  EXPECT_EQ(one.visual.rows(), 1);
  // The single-state baseline is the mixture centres of the visual states on the path (an FHMM:
  // the visual chain follows the audio chain's path).
  o.viterbi_only = true;
  const auto phones = Ids({"SIL", "B", "AA", "SIL"});
  const Eigen::MatrixXf audio = Audio(phones, {3, 3, 3, 3}, nullptr);
  const AvModel fhmm = System("ph-fhmm");
  const SegmentResult v = ConvertUtterance(fhmm, rec, audio, o);
  EXPECT_EQ(v.iterations, 0);
  const ChainParams& vis = fhmm.chains[1];
  EXPECT_TRUE(v.visual.row(10).isApprox(
      vis.streams[0].gmms[PhonemeIndex("B") * kS + 0].means().row(0).cast<float>(), 1e-5f));
  EXPECT_THROW(ConvertUtterance(System("ph-hmm"), rec, Eigen::MatrixXf(), o),
               std::invalid_argument);
  StreamConverterOptions bad;
  bad.max_segment = 10;
  EXPECT_THROW(StreamConverter(sys, rec, bad), std::invalid_argument);
}

TEST(Evaluation, AmseAndAccFollowTheirDefinitions) {
  std::mt19937 rng(3);
  std::normal_distribution<float> n(0.0f, 1.0f);
  Eigen::MatrixXf a(200, 3), p(200, 3);
  for (int t = 0; t < 200; ++t) {
    for (int i = 0; i < 3; ++i) {
      a(t, i) = n(rng);
      p(t, i) = (i == 0 ? 2.0f * a(t, i) + 1.0f : i == 1 ? -a(t, i) : n(rng));
    }
  }
  ScoreAccumulator acc;
  acc.Add(p.topRows(50), a.topRows(50));  // in two parts: the sums are over all frames
  acc.Add(p.bottomRows(150), a.bottomRows(150));
  const Scores s = acc.Result();
  EXPECT_EQ(s.frames, 200);
  EXPECT_NEAR(acc.Correlation(0), 1.0, 1e-9);
  EXPECT_NEAR(acc.Correlation(1), -1.0, 1e-9);
  EXPECT_LT(std::abs(acc.Correlation(2)), 0.25);
  EXPECT_NEAR(s.acc, (1.0 - 1.0 + acc.Correlation(2)) / 3.0, 1e-12);
  double norm = 0.0;
  for (int t = 0; t < 200; ++t) norm += (p.row(t) - a.row(t)).cast<double>().norm();
  EXPECT_NEAR(s.amse, norm / 200.0, 1e-9);
  // A constant prediction correlates with nothing.
  ScoreAccumulator flat;
  flat.Add(Eigen::MatrixXf::Constant(200, 3, 2.0f), a);
  EXPECT_EQ(flat.Result().acc, 0.0);
  EXPECT_THROW(acc.Add(p, a.leftCols(2)), std::invalid_argument);
  // The 3-frame moving average.
  Eigen::MatrixXf x(4, 1);
  x << 0, 3, 6, 3;
  const Eigen::MatrixXf m = MovingAverage(x);
  EXPECT_FLOAT_EQ(m(0, 0), 1.5f);
  EXPECT_FLOAT_EQ(m(1, 0), 3.0f);
  EXPECT_FLOAT_EQ(m(2, 0), 4.0f);
  EXPECT_FLOAT_EQ(m(3, 0), 4.5f);
}

TEST(Evaluation, StateMeansOracle) {
  AvUtterance u;
  u.id = "u";
  u.phonemes = Ids({"SIL", "B", "SIL"});
  u.phoneme_starts = {0, 5, 15, 20};
  u.audio = Eigen::MatrixXf::Zero(20, 39);
  u.visual.resize(20, 2);
  for (int t = 0; t < 20; ++t) u.visual.row(t) << static_cast<float>(t), 1.0f;
  const StateMeans sm = StateMeans::Estimate({u}, 5);
  // B spans frames 5..14: its 5 states hold frames 5-6, 7-8, ... with means 5.5, 7.5, ...
  const Eigen::MatrixXf look = sm.Lookup(Ids({"B"}), {0, 10});
  EXPECT_FLOAT_EQ(look(0, 0), 5.5f);
  EXPECT_FLOAT_EQ(look(9, 0), 13.5f);
  // An unseen phoneme takes the global mean.
  EXPECT_FLOAT_EQ(sm.Lookup(Ids({"AA"}), {0, 2})(0, 0), 9.5f);
  const StateMeans back = StateMeans::Parse(sm.Serialize(), "sm");
  EXPECT_TRUE(back.Lookup(Ids({"B"}), {0, 10}).isApprox(look));
  std::string bytes = sm.Serialize();
  bytes[30] ^= 1;
  EXPECT_THROW(StateMeans::Parse(bytes, "sm"), std::runtime_error);
  EXPECT_THROW(StateMeans::Parse(bytes.substr(0, 20), "sm"), std::runtime_error);
  EXPECT_THROW(StateMeans::Estimate({u.AudioOnly()}), std::invalid_argument);
}

}  // namespace
}  // namespace chmm
