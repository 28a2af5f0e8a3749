// The AV models: utterance lattices, statistics and update (see av_model.h).
#include "chmm/av_model.h"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>

#include "chmm/binio.h"
#include "logmath.h"

namespace chmm {

namespace {

constexpr double kNegInf = -std::numeric_limits<double>::infinity();
// Frames whose class occupation is below this add nothing to the GMM statistics: they would add
// less than 1e-10 of a frame, and skipping them saves most of the accumulation.
constexpr double kMinFrameOccupation = 1e-10;
constexpr uint32_t kMaxNameBytes = 256;
constexpr uint32_t kMaxStatesPerUnit = 16;
constexpr uint32_t kMaxDim = 1 << 16;

double LogProb(double p) { return p > 0.0 ? std::log(p) : kNegInf; }

bool FixedByEq19(bool coupled, int chain, int d) {
  return coupled && ((chain == 0 && d == 0) || (chain == 1 && d == 2));
}

// Row-major copy of an utterance's stream: one frame a row, contiguous, for the per-frame
// accumulation.
using RowFrames = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

RowFrames StreamFrames(const AvUtterance& utt, Feature f) {
  switch (f) {
    case Feature::kAudio:
      return utt.audio;
    case Feature::kVisual:
      return utt.visual;
    case Feature::kJoint: {
      RowFrames x(utt.audio.rows(), utt.audio.cols() + utt.visual.cols());
      x << utt.audio, utt.visual;
      return x;
    }
  }
  return {};
}

int CheckUtterance(const AvModel& model, const AvUtterance& utt) {
  const bool audio = model.UsesAudio();
  const bool visual = model.UsesVisual();
  int frames = -1;
  if (audio) {
    if (utt.audio.cols() != model.audio_dim) {
      throw std::invalid_argument(utt.id + ": audio features have " +
                                  std::to_string(utt.audio.cols()) + " dimensions, model " +
                                  model.name + " wants " + std::to_string(model.audio_dim));
    }
    frames = static_cast<int>(utt.audio.rows());
  }
  if (visual) {
    if (utt.visual.cols() != model.visual_dim) {
      throw std::invalid_argument(utt.id + ": visual features have " +
                                  std::to_string(utt.visual.cols()) + " dimensions, model " +
                                  model.name + " wants " + std::to_string(model.visual_dim));
    }
    if (frames >= 0 && utt.visual.rows() != frames) {
      throw std::invalid_argument(utt.id + ": " + std::to_string(utt.audio.rows()) +
                                  " audio frames but " + std::to_string(utt.visual.rows()) +
                                  " visual frames");
    }
    frames = static_cast<int>(utt.visual.rows());
  }
  if (frames < 1) throw std::invalid_argument(utt.id + ": no frames");
  if (utt.phonemes.empty()) throw std::invalid_argument(utt.id + ": empty label sequence");
  for (PhonemeId p : utt.phonemes) {
    if (p < 0 || p >= NumPhonemes()) {
      throw std::invalid_argument(utt.id + ": phoneme id " + std::to_string(p) + " out of range");
    }
  }
  return frames;
}

// Component log-likelihoods of several GMMs of one dimension on the same frames with one matrix
// product in single precision: [y, y²] (T x 2D) times the stacked [(μ - c)/σ², -1/(2σ²)] of every
// component, where y = x - c and c is the utterance's mean frame. The shift changes nothing
// mathematically ((x - μ) = (y - (μ - c))), but keeps every term of the sums near the scale of
// the variances, so float rounding stays far below what EM's monotonicity check can see (without
// it, energies near 80 with variances near 3 make terms of 2000 that cancel). The constant part
// is computed in double.
void ComponentTerms(const std::vector<const DiagGmm*>& gmms, const RowFrames& x,
                    std::vector<Eigen::MatrixXd>* comp, std::vector<Eigen::VectorXd>* total) {
  const Eigen::Index dim = x.cols();
  const Eigen::RowVectorXd centre = x.cast<double>().colwise().mean();
  Eigen::Index rows = 0;
  for (const DiagGmm* g : gmms) rows += g->NumComponents();
  Eigen::MatrixXf params(rows, 2 * dim);
  Eigen::VectorXd gconst(rows);
  Eigen::Index r = 0;
  const double log_2pi = std::log(2.0 * M_PI);
  for (const DiagGmm* g : gmms) {
    const Eigen::Index k = g->NumComponents();
    for (Eigen::Index i = 0; i < k; ++i) {
      const Eigen::RowVectorXd mu = g->means().row(i) - centre;
      const Eigen::RowVectorXd iv = g->inv_vars().row(i);
      params.block(r + i, 0, 1, dim) = mu.cwiseProduct(iv).cast<float>();
      params.block(r + i, dim, 1, dim) = (-0.5 * iv).cast<float>();
      gconst[r + i] = std::log(g->weights()[i]) -
                      0.5 * (static_cast<double>(dim) * log_2pi +
                             g->variances().row(i).array().log().sum() +
                             mu.cwiseProduct(mu).cwiseProduct(iv).sum());
    }
    r += k;
  }
  Eigen::MatrixXf block(x.rows(), 2 * dim);
  block.leftCols(dim) = x.rowwise() - centre.cast<float>();
  block.rightCols(dim) = block.leftCols(dim).array().square();
  const Eigen::MatrixXf prod = block * params.transpose();
  comp->resize(gmms.size());
  total->resize(gmms.size());
  r = 0;
  for (size_t i = 0; i < gmms.size(); ++i) {
    const Eigen::Index k = gmms[i]->NumComponents();
    Eigen::MatrixXd& c = (*comp)[i];
    c = prod.middleCols(r, k).cast<double>();
    c.rowwise() += gconst.segment(r, k).transpose();
    (*total)[i] = internal::RowLogSumExp(c);
    r += k;
  }
}

void PutString(std::string* out, const std::string& s) {
  binio::PutU32(out, static_cast<uint32_t>(s.size()));
  out->append(s);
}

class Reader {
 public:
  Reader(const char*& p, const char* end, const std::string& name) : p_(p), end_(end), name_(name) {}
  uint32_t U32(const char* what) {
    Need(4, what);
    const uint32_t v = binio::GetU32(reinterpret_cast<const unsigned char*>(p_));
    p_ += 4;
    return v;
  }
  double F64(const char* what) {
    Need(8, what);
    const double v = binio::GetF64(reinterpret_cast<const unsigned char*>(p_));
    p_ += 8;
    return v;
  }
  std::string String(uint32_t max, const char* what) {
    const uint32_t n = U32(what);
    if (n > max) Fail(std::string(what) + " is " + std::to_string(n) + " bytes long");
    Need(n, what);
    std::string s(p_, n);
    p_ += n;
    return s;
  }
  [[noreturn]] void Fail(const std::string& why) const {
    throw std::runtime_error(name_ + ": " + why);
  }
  const char*& p() { return p_; }
  const char* end() const { return end_; }

 private:
  void Need(size_t n, const char* what) const {
    if (static_cast<size_t>(end_ - p_) < n) Fail(std::string("truncated in ") + what);
  }
  const char*& p_;
  const char* end_;
  const std::string& name_;
};

}  // namespace

// ---------------------------------------------------------------------------------------------------
// Names and the six systems

const char* StructureName(Structure s) {
  switch (s) {
    case Structure::kHmm:
      return "hmm";
    case Structure::kMshmm:
      return "mshmm";
    case Structure::kFhmm:
      return "fhmm";
    case Structure::kChmm:
      return "chmm";
  }
  return "?";
}

const char* UnitSetName(UnitSet u) { return u == UnitSet::kPhoneme ? "phoneme" : "viseme"; }

const char* FeatureName(Feature f) {
  switch (f) {
    case Feature::kAudio:
      return "audio";
    case Feature::kVisual:
      return "visual";
    case Feature::kJoint:
      return "joint";
  }
  return "?";
}

int NumUnits(UnitSet u) { return u == UnitSet::kPhoneme ? NumPhonemes() : NumVisemes(); }

int UnitOf(UnitSet u, PhonemeId p) { return u == UnitSet::kPhoneme ? p : VisemeOf(p); }

const std::vector<SystemSpec>& TableSystems() {
  static const std::vector<SystemSpec> systems = {
      {"ph-hmm", Structure::kHmm, UnitSet::kPhoneme},
      {"ph-mshmm", Structure::kMshmm, UnitSet::kPhoneme},
      {"ph-fhmm", Structure::kFhmm, UnitSet::kPhoneme},
      {"ph-vi-fhmm", Structure::kFhmm, UnitSet::kViseme},
      {"ph-chmm", Structure::kChmm, UnitSet::kPhoneme},
      {"ph-vi-chmm", Structure::kChmm, UnitSet::kViseme},
  };
  return systems;
}

const SystemSpec& FindSystem(const std::string& name) {
  std::string names;
  for (const SystemSpec& s : TableSystems()) {
    if (s.name == name) return s;
    names += (names.empty() ? "" : ", ") + s.name;
  }
  throw std::invalid_argument("unknown system '" + name + "' (the systems are " + names + ")");
}

// ---------------------------------------------------------------------------------------------------
// AvModel

AvModel AvModel::Create(const std::string& name, Structure structure, UnitSet visual_units,
                        int states_per_unit, int audio_dim, int visual_dim, Feature hmm_feature) {
  if (states_per_unit < 1 || states_per_unit > static_cast<int>(kMaxStatesPerUnit)) {
    throw std::invalid_argument("AvModel: " + std::to_string(states_per_unit) +
                                " states a unit (1.." + std::to_string(kMaxStatesPerUnit) + ")");
  }
  AvModel m;
  m.name = name;
  m.structure = structure;
  m.audio_dim = audio_dim;
  m.visual_dim = visual_dim;
  auto make_chain = [&](UnitSet units, std::vector<Feature> features, int chain_index) {
    ChainParams c;
    c.units = units;
    c.states_per_unit = states_per_unit;
    const int classes = c.NumClasses();
    const bool coupled = structure == Structure::kChmm;
    c.stay = Eigen::MatrixXd::Constant(classes, coupled ? 3 : 1, 0.5);
    if (coupled) c.stay.col(chain_index == 0 ? 0 : 2).setOnes();
    for (Feature f : features) {
      StreamParams s;
      s.feature = f;
      const int dim = m.FeatureDim(f);
      if (dim < 1) {
        throw std::invalid_argument("AvModel " + name + ": the " + FeatureName(f) +
                                    " feature has no dimensions");
      }
      s.gmms.assign(classes, DiagGmm(1, dim));
      c.streams.push_back(std::move(s));
    }
    m.chains.push_back(std::move(c));
  };
  switch (structure) {
    case Structure::kHmm:
      make_chain(hmm_feature == Feature::kVisual ? visual_units : UnitSet::kPhoneme, {hmm_feature},
                 0);
      break;
    case Structure::kMshmm:
      make_chain(UnitSet::kPhoneme, {Feature::kAudio, Feature::kVisual}, 0);
      break;
    case Structure::kFhmm:
    case Structure::kChmm:
      make_chain(UnitSet::kPhoneme, {Feature::kAudio}, 0);
      make_chain(visual_units, {Feature::kVisual}, 1);
      break;
  }
  return m;
}

AvModel AvModel::CreateSystem(const SystemSpec& spec, int states_per_unit, int audio_dim,
                              int visual_dim) {
  return Create(spec.name, spec.structure, spec.visual_units, states_per_unit, audio_dim,
                visual_dim, Feature::kJoint);
}

bool AvModel::UsesAudio() const {
  for (const ChainParams& c : chains) {
    for (const StreamParams& s : c.streams) {
      if (s.feature != Feature::kVisual) return true;
    }
  }
  return false;
}

bool AvModel::UsesVisual() const {
  for (const ChainParams& c : chains) {
    for (const StreamParams& s : c.streams) {
      if (s.feature != Feature::kAudio) return true;
    }
  }
  return false;
}

int AvModel::FeatureDim(Feature f) const {
  switch (f) {
    case Feature::kAudio:
      return audio_dim;
    case Feature::kVisual:
      return visual_dim;
    case Feature::kJoint:
      return audio_dim + visual_dim;
  }
  return 0;
}

int AvModel::NumComponents(Feature f) const {
  for (const ChainParams& c : chains) {
    for (const StreamParams& s : c.streams) {
      if (s.feature == f && !s.gmms.empty()) return s.gmms[0].NumComponents();
    }
  }
  return 0;
}

std::string AvModel::Problem() const {
  std::ostringstream err;
  const size_t want_chains =
      (structure == Structure::kFhmm || structure == Structure::kChmm) ? 2 : 1;
  if (chains.size() != want_chains) {
    err << "a " << StructureName(structure) << " has " << want_chains << " chain(s), not "
        << chains.size();
    return err.str();
  }
  if (audio_dim < 0 || visual_dim < 0 || audio_dim > static_cast<int>(kMaxDim) ||
      visual_dim > static_cast<int>(kMaxDim)) {
    return "feature dimensions out of range";
  }
  const bool coupled = Coupled();
  for (size_t c = 0; c < chains.size(); ++c) {
    const ChainParams& ch = chains[c];
    const std::string where = "chain " + std::to_string(c) + ": ";
    if (ch.states_per_unit < 1 || ch.states_per_unit > static_cast<int>(kMaxStatesPerUnit)) {
      return where + "states per unit out of range";
    }
    if (ch.states_per_unit != chains[0].states_per_unit) {
      return where + "states per unit differ between the chains";
    }
    const int classes = ch.NumClasses();
    if (ch.stay.rows() != classes || ch.stay.cols() != (coupled ? 3 : 1)) {
      err << where << "transition table is " << ch.stay.rows() << " x " << ch.stay.cols()
          << ", not " << classes << " x " << (coupled ? 3 : 1);
      return err.str();
    }
    for (int k = 0; k < classes; ++k) {
      for (int d = 0; d < ch.stay.cols(); ++d) {
        const double p = ch.stay(k, d);
        if (!(p >= 0.0 && p <= 1.0)) {
          err << where << "P(stay) of class " << k << " is " << p;
          return err.str();
        }
        if (FixedByEq19(coupled, static_cast<int>(c), d) && p != 1.0) {
          err << where << "class " << k << " may move two states away from the other chain"
              << " (Eq. 19 requires P(stay) = 1 there)";
          return err.str();
        }
      }
    }
    std::vector<Feature> want;
    switch (structure) {
      case Structure::kHmm:
        if (ch.streams.size() != 1) return where + "an HMM has one stream";
        want = {ch.streams[0].feature};
        break;
      case Structure::kMshmm:
        want = {Feature::kAudio, Feature::kVisual};
        break;
      default:
        want = {c == 0 ? Feature::kAudio : Feature::kVisual};
    }
    if (ch.streams.size() != want.size()) return where + "wrong number of streams";
    if (c == 0 && structure != Structure::kHmm && ch.units != UnitSet::kPhoneme) {
      return where + "the audio chain has phoneme states";
    }
    for (size_t s = 0; s < want.size(); ++s) {
      const StreamParams& st = ch.streams[s];
      if (st.feature != want[s]) return where + "stream " + std::to_string(s) + " has the wrong feature";
      const int dim = FeatureDim(st.feature);
      if (dim < 1) return where + std::string(FeatureName(st.feature)) + " feature has no dimensions";
      if (st.gmms.size() != static_cast<size_t>(classes)) {
        return where + "stream " + std::to_string(s) + " has " + std::to_string(st.gmms.size()) +
               " densities for " + std::to_string(classes) + " classes";
      }
      for (const DiagGmm& g : st.gmms) {
        if (g.NumComponents() < 1 || g.Dim() != dim) {
          return where + "a density of stream " + std::to_string(s) + " has the wrong dimension";
        }
      }
    }
  }
  return "";
}

void AvModel::Serialize(std::string* out) const {
  const std::string why = Problem();
  if (!why.empty()) throw std::invalid_argument("AvModel " + name + ": " + why);
  out->append("AVMD", 4);
  PutString(out, name);
  binio::PutU32(out, static_cast<uint32_t>(structure));
  binio::PutU32(out, static_cast<uint32_t>(audio_dim));
  binio::PutU32(out, static_cast<uint32_t>(visual_dim));
  binio::PutU32(out, static_cast<uint32_t>(chains.size()));
  for (const ChainParams& c : chains) {
    binio::PutU32(out, static_cast<uint32_t>(c.units));
    binio::PutU32(out, static_cast<uint32_t>(c.states_per_unit));
    binio::PutU32(out, static_cast<uint32_t>(c.stay.cols()));
    for (Eigen::Index k = 0; k < c.stay.rows(); ++k) {
      for (Eigen::Index d = 0; d < c.stay.cols(); ++d) binio::PutF64(out, c.stay(k, d));
    }
    binio::PutU32(out, static_cast<uint32_t>(c.streams.size()));
    for (const StreamParams& s : c.streams) {
      binio::PutU32(out, static_cast<uint32_t>(s.feature));
      for (const DiagGmm& g : s.gmms) WriteDiagGmm(out, g);
    }
  }
}

AvModel AvModel::Parse(const char*& p, const char* end, const std::string& name) {
  const char* start = p;
  const char* q = p;
  Reader r(q, end, name);
  if (end - q < 4 || std::string(q, 4) != "AVMD") r.Fail("not an AV model (no AVMD tag)");
  q += 4;
  AvModel m;
  m.name = r.String(kMaxNameBytes, "model name");
  const uint32_t structure = r.U32("structure");
  if (structure > static_cast<uint32_t>(Structure::kChmm)) r.Fail("unknown structure");
  m.structure = static_cast<Structure>(structure);
  m.audio_dim = static_cast<int>(r.U32("audio dimension"));
  m.visual_dim = static_cast<int>(r.U32("visual dimension"));
  if (m.audio_dim > static_cast<int>(kMaxDim) || m.visual_dim > static_cast<int>(kMaxDim)) {
    r.Fail("feature dimension out of range");
  }
  const uint32_t num_chains = r.U32("chain count");
  if (num_chains < 1 || num_chains > 2) r.Fail("chain count " + std::to_string(num_chains));
  for (uint32_t c = 0; c < num_chains; ++c) {
    ChainParams ch;
    const uint32_t units = r.U32("unit set");
    if (units > 1) r.Fail("unknown unit set");
    ch.units = static_cast<UnitSet>(units);
    const uint32_t n = r.U32("states per unit");
    if (n < 1 || n > kMaxStatesPerUnit) r.Fail("states per unit " + std::to_string(n));
    ch.states_per_unit = static_cast<int>(n);
    const uint32_t cols = r.U32("transition columns");
    if (cols != 1 && cols != 3) r.Fail("transition table with " + std::to_string(cols) + " columns");
    const int classes = ch.NumClasses();
    ch.stay.resize(classes, cols);
    for (int k = 0; k < classes; ++k) {
      for (uint32_t d = 0; d < cols; ++d) ch.stay(k, d) = r.F64("transitions");
    }
    const uint32_t streams = r.U32("stream count");
    if (streams < 1 || streams > 2) r.Fail("stream count " + std::to_string(streams));
    for (uint32_t s = 0; s < streams; ++s) {
      StreamParams st;
      const uint32_t f = r.U32("stream feature");
      if (f > static_cast<uint32_t>(Feature::kJoint)) r.Fail("unknown stream feature");
      st.feature = static_cast<Feature>(f);
      st.gmms.reserve(classes);
      for (int k = 0; k < classes; ++k) {
        st.gmms.push_back(ReadDiagGmm(q, end, name + " chain " + std::to_string(c) + " class " +
                                                  std::to_string(k)));
      }
      ch.streams.push_back(std::move(st));
    }
    m.chains.push_back(std::move(ch));
  }
  const std::string why = m.Problem();
  if (!why.empty()) r.Fail(why);
  (void)start;
  p = q;
  return m;
}

// ---------------------------------------------------------------------------------------------------
// Lattices

std::vector<int> PositionClasses(const ChainParams& chain, const std::vector<PhonemeId>& labels) {
  const int n = chain.states_per_unit;
  std::vector<int> classes(labels.size() * n);
  for (size_t u = 0; u < labels.size(); ++u) {
    const int unit = UnitOf(chain.units, labels[u]);
    for (int k = 0; k < n; ++k) classes[u * n + k] = unit * n + k;
  }
  return classes;
}

UtteranceLattice BuildLattice(const AvModel& model, const AvUtterance& utt) {
  const int frames = CheckUtterance(model, utt);
  UtteranceLattice lat;
  const size_t num_chains = model.chains.size();
  lat.classes.resize(num_chains);
  lat.loglik.resize(num_chains);
  for (size_t c = 0; c < num_chains; ++c) {
    const ChainParams& ch = model.chains[c];
    lat.classes[c] = PositionClasses(ch, utt.phonemes);
    const std::vector<int>& classes = lat.classes[c];
    Eigen::MatrixXd& ll = lat.loglik[c];
    ll = Eigen::MatrixXd::Zero(frames, static_cast<Eigen::Index>(classes.size()));
    for (size_t s = 0; s < ch.streams.size(); ++s) {
      const StreamParams& st = ch.streams[s];
      UtteranceLattice::StreamTerms terms;
      terms.chain = static_cast<int>(c);
      terms.stream = static_cast<int>(s);
      terms.frames = StreamFrames(utt, st.feature);
      terms.distinct = classes;
      std::sort(terms.distinct.begin(), terms.distinct.end());
      terms.distinct.erase(std::unique(terms.distinct.begin(), terms.distinct.end()),
                           terms.distinct.end());
      std::vector<const DiagGmm*> gmms;
      for (int k : terms.distinct) gmms.push_back(&st.gmms[k]);
      ComponentTerms(gmms, terms.frames, &terms.comp, &terms.total);
      for (size_t p = 0; p < classes.size(); ++p) {
        const size_t i = std::lower_bound(terms.distinct.begin(), terms.distinct.end(),
                                          classes[p]) -
                         terms.distinct.begin();
        ll.col(static_cast<Eigen::Index>(p)) += terms.total[i];
      }
      lat.terms.push_back(std::move(terms));
    }
  }
  if (model.Coupled()) {
    CoupledTransitions& ct = lat.coupled;
    const int sa = static_cast<int>(lat.classes[0].size());
    const int sv = static_cast<int>(lat.classes[1].size());
    ct.num_audio_states = sa;
    ct.num_visual_states = sv;
    ct.log_stay_a = Eigen::MatrixXd::Constant(sa, 3, kNegInf);
    ct.log_advance_a = ct.log_stay_a;
    ct.log_stay_v = ct.log_stay_a;
    ct.log_advance_v = ct.log_stay_a;
    for (int i = 0; i < sa; ++i) {
      for (int d = 0; d < 3; ++d) {
        const int j = i + d - 1;
        if (j < 0 || j >= sv) continue;
        const double pa = model.chains[0].stay(lat.classes[0][i], d);
        const double pv = model.chains[1].stay(lat.classes[1][j], d);
        ct.log_stay_a(i, d) = LogProb(pa);
        ct.log_advance_a(i, d) = LogProb(1.0 - pa);
        ct.log_stay_v(i, d) = LogProb(pv);
        ct.log_advance_v(i, d) = LogProb(1.0 - pv);
      }
    }
  } else {
    for (size_t c = 0; c < num_chains; ++c) {
      ChainTransitions t;
      const std::vector<int>& classes = lat.classes[c];
      t.log_stay.resize(static_cast<Eigen::Index>(classes.size()));
      t.log_advance.resize(t.log_stay.size());
      for (size_t p = 0; p < classes.size(); ++p) {
        const double stay = model.chains[c].stay(classes[p], 0);
        t.log_stay[p] = LogProb(stay);
        t.log_advance[p] = LogProb(1.0 - stay);
      }
      lat.chain_trans.push_back(std::move(t));
    }
  }
  return lat;
}

double UtteranceLogLikelihood(const AvModel& model, const AvUtterance& utt) {
  const UtteranceLattice lat = BuildLattice(model, utt);
  if (model.Coupled()) {
    const CoupledPosteriors post = CoupledForwardBackward(lat.loglik[0], lat.loglik[1], lat.coupled);
    return post.ok ? post.log_likelihood : kNegInf;
  }
  double total = 0.0;
  for (size_t c = 0; c < lat.loglik.size(); ++c) {
    const ChainPosteriors post = ForwardBackward(lat.loglik[c], lat.chain_trans[c]);
    if (!post.ok) return kNegInf;
    total += post.log_likelihood;
  }
  return total;
}

// ---------------------------------------------------------------------------------------------------
// AvAccumulator

AvAccumulator::AvAccumulator(const AvModel& model) {
  gmm.resize(model.chains.size());
  stay_count.resize(model.chains.size());
  advance_count.resize(model.chains.size());
  for (size_t c = 0; c < model.chains.size(); ++c) {
    const ChainParams& ch = model.chains[c];
    for (const StreamParams& s : ch.streams) {
      std::vector<AccumDiagGmm> accs;
      accs.reserve(s.gmms.size());
      for (const DiagGmm& g : s.gmms) accs.emplace_back(g);
      gmm[c].push_back(std::move(accs));
    }
    stay_count[c] = Eigen::MatrixXd::Zero(ch.stay.rows(), ch.stay.cols());
    advance_count[c] = stay_count[c];
  }
}

void AvAccumulator::Add(const AvAccumulator& other) {
  if (other.gmm.size() != gmm.size()) throw std::invalid_argument("AvAccumulator: size mismatch");
  for (size_t c = 0; c < gmm.size(); ++c) {
    for (size_t s = 0; s < gmm[c].size(); ++s) {
      for (size_t k = 0; k < gmm[c][s].size(); ++k) gmm[c][s][k].Add(other.gmm[c][s][k]);
    }
    stay_count[c] += other.stay_count[c];
    advance_count[c] += other.advance_count[c];
  }
  log_likelihood_ += other.log_likelihood_;
  frames_ += other.frames_;
  utterances_ += other.utterances_;
  impossible_ += other.impossible_;
}

double AvAccumulator::Accumulate(const AvModel& model, const AvUtterance& utt, Mode mode) {
  if (mode == Mode::kViterbi) {
    const UtteranceLattice lat = BuildLattice(model, utt);
    std::vector<std::vector<int>> positions(model.chains.size());
    double logp = 0.0;
    if (model.Coupled()) {
      const CoupledPath path = CoupledViterbi(lat.loglik[0], lat.loglik[1], lat.coupled);
      if (!path.ok) {
        ++impossible_;
        return kNegInf;
      }
      positions[0] = path.audio_states;
      positions[1] = path.visual_states;
      logp = path.log_prob;
    } else {
      for (size_t c = 0; c < model.chains.size(); ++c) {
        const ChainPath path = Viterbi(lat.loglik[c], lat.chain_trans[c]);
        if (!path.ok) {
          ++impossible_;
          return kNegInf;
        }
        positions[c] = path.states;
        logp += path.log_prob;
      }
    }
    AccumulateHard(model, utt, positions);
    log_likelihood_ += logp;
    return logp;
  }

  const UtteranceLattice lat = BuildLattice(model, utt);
  const size_t num_chains = model.chains.size();
  std::vector<Eigen::MatrixXd> gammas(num_chains);
  double loglik = 0.0;
  if (model.Coupled()) {
    CoupledPosteriors post = CoupledForwardBackward(lat.loglik[0], lat.loglik[1], lat.coupled);
    if (!post.ok) {
      ++impossible_;
      return kNegInf;
    }
    loglik = post.log_likelihood;
    gammas[0] = std::move(post.gamma_a);
    gammas[1] = std::move(post.gamma_v);
    const int sa = lat.coupled.num_audio_states;
    const int sv = lat.coupled.num_visual_states;
    for (int i = 0; i < sa; ++i) {
      for (int d = 0; d < 3; ++d) {
        const int j = i + d - 1;
        if (j < 0 || j >= sv) continue;
        stay_count[0](lat.classes[0][i], d) += post.stay_counts_a(i, d);
        advance_count[0](lat.classes[0][i], d) += post.advance_counts_a(i, d);
        stay_count[1](lat.classes[1][j], d) += post.stay_counts_v(i, d);
        advance_count[1](lat.classes[1][j], d) += post.advance_counts_v(i, d);
      }
    }
  } else {
    std::vector<ChainPosteriors> posts;
    for (size_t c = 0; c < num_chains; ++c) {
      posts.push_back(ForwardBackward(lat.loglik[c], lat.chain_trans[c]));
      if (!posts.back().ok) {
        ++impossible_;
        return kNegInf;
      }
    }
    for (size_t c = 0; c < num_chains; ++c) {
      loglik += posts[c].log_likelihood;
      for (size_t p = 0; p < lat.classes[c].size(); ++p) {
        stay_count[c](lat.classes[c][p], 0) += posts[c].stay_counts[p];
        advance_count[c](lat.classes[c][p], 0) += posts[c].advance_counts[p];
      }
      gammas[c] = std::move(posts[c].gamma);
    }
  }

  for (const UtteranceLattice::StreamTerms& terms : lat.terms) {
    const RowFrames& x = terms.frames;
    const std::vector<int>& classes = lat.classes[terms.chain];
    const Eigen::MatrixXd& gamma = gammas[terms.chain];
    // Occupation of each distinct class: its positions' gammas summed.
    Eigen::MatrixXd occ = Eigen::MatrixXd::Zero(gamma.rows(),
                                                static_cast<Eigen::Index>(terms.distinct.size()));
    for (size_t p = 0; p < classes.size(); ++p) {
      const Eigen::Index i = std::lower_bound(terms.distinct.begin(), terms.distinct.end(),
                                              classes[p]) -
                             terms.distinct.begin();
      occ.col(i) += gamma.col(static_cast<Eigen::Index>(p));
    }
    Eigen::VectorXd post;
    for (size_t i = 0; i < terms.distinct.size(); ++i) {
      AccumDiagGmm& acc = gmm[terms.chain][terms.stream][terms.distinct[i]];
      const Eigen::MatrixXd& comp = terms.comp[i];
      for (Eigen::Index t = 0; t < occ.rows(); ++t) {
        const double w = occ(t, static_cast<Eigen::Index>(i));
        if (!(w > kMinFrameOccupation)) continue;
        post = (comp.row(t).array() - terms.total[i][t]).exp().matrix().transpose();
        acc.AccumulateFromPosteriors(x.row(t).data(), post, w);
      }
    }
  }
  log_likelihood_ += loglik;
  frames_ += utt.NumFrames();
  ++utterances_;
  return loglik;
}

void AvAccumulator::AccumulateHard(const AvModel& model, const AvUtterance& utt,
                                   const std::vector<std::vector<int>>& positions) {
  const size_t num_chains = model.chains.size();
  std::vector<std::vector<int>> classes(num_chains);
  for (size_t c = 0; c < num_chains; ++c) classes[c] = PositionClasses(model.chains[c], utt.phonemes);
  const int frames = CheckUtterance(model, utt);
  std::map<Feature, RowFrames> features;
  for (size_t c = 0; c < num_chains; ++c) {
    const ChainParams& ch = model.chains[c];
    const std::vector<int>& pos = positions[c];
    for (size_t s = 0; s < ch.streams.size(); ++s) {
      const StreamParams& st = ch.streams[s];
      auto it = features.find(st.feature);
      if (it == features.end()) it = features.emplace(st.feature, StreamFrames(utt, st.feature)).first;
      for (int t = 0; t < frames; ++t) {
        const int k = classes[c][pos[t]];
        gmm[c][s][k].AccumulateForFrame(st.gmms[k], it->second.row(t).data(), 1.0);
      }
    }
    const int last = static_cast<int>(classes[c].size()) - 1;
    for (int t = 1; t <= frames; ++t) {
      const int from = pos[t - 1];
      // t == frames: the exit after the last frame, from the last position.
      const int to = t < frames ? pos[t] : (from == last ? from + 1 : -1);
      if (to != from && to != from + 1) continue;  // a jump (an empty state) or no exit
      int d = 0;
      if (model.Coupled()) {
        const int i = positions[0][t - 1];
        const int j = positions[1][t - 1];
        if (std::abs(i - j) > 1) continue;
        d = j - i + 1;
        if (FixedByEq19(true, static_cast<int>(c), d)) continue;
      }
      (to == from ? stay_count[c] : advance_count[c])(classes[c][from], d) += 1.0;
    }
  }
  frames_ += frames;
  ++utterances_;
}

void AvAccumulator::AccumulateSegmentation(const AvModel& model, const AvUtterance& utt) {
  const int frames = CheckUtterance(model, utt);
  const std::vector<int>& starts = utt.phoneme_starts;
  if (starts.size() != utt.phonemes.size() + 1 || starts.front() != 0 || starts.back() != frames) {
    throw std::invalid_argument(utt.id + ": the phone alignment does not cover the " +
                                std::to_string(frames) + " frames");
  }
  const int n = model.chains[0].states_per_unit;
  std::vector<int> pos(frames);
  for (size_t u = 0; u < utt.phonemes.size(); ++u) {
    const int s = starts[u];
    const int e = starts[u + 1];
    if (e < s) throw std::invalid_argument(utt.id + ": phone alignment goes backwards");
    const int len = e - s;
    for (int t = s; t < e; ++t) {
      pos[t] = static_cast<int>(u) * n + std::min(n - 1, (t - s) * n / len);
    }
  }
  AccumulateHard(model, utt, std::vector<std::vector<int>>(model.chains.size(), pos));
}

// ---------------------------------------------------------------------------------------------------
// Update

void GlobalMoments(const std::vector<AvUtterance>& utts, Feature f, Eigen::VectorXd* mean,
                   Eigen::VectorXd* var) {
  Eigen::VectorXd sum, sq;
  double n = 0.0;
  for (const AvUtterance& u : utts) {
    if (f != Feature::kAudio && u.visual.size() == 0) continue;
    if (f != Feature::kVisual && u.audio.size() == 0) continue;
    const RowFrames x = StreamFrames(u, f);
    if (sum.size() == 0) {
      sum = Eigen::VectorXd::Zero(x.cols());
      sq = sum;
    }
    if (x.cols() != sum.size()) continue;
    const Eigen::MatrixXd xd = x.cast<double>();
    sum += xd.colwise().sum().transpose();
    sq += xd.array().square().matrix().colwise().sum().transpose();
    n += static_cast<double>(x.rows());
  }
  if (n < 2.0) {
    *mean = Eigen::VectorXd();
    *var = Eigen::VectorXd();
    return;
  }
  *mean = sum / n;
  *var = sq / n - mean->array().square().matrix();
}

VarianceFloors ComputeVarianceFloors(const std::vector<AvUtterance>& utts) {
  VarianceFloors f;
  Eigen::VectorXd mean;
  GlobalMoments(utts, Feature::kAudio, &mean, &f.audio);
  GlobalMoments(utts, Feature::kVisual, &mean, &f.visual);
  GlobalMoments(utts, Feature::kJoint, &mean, &f.joint);
  return f;
}

AvUpdateStats UpdateAvModel(const AvUpdateOptions& opts, const AvAccumulator& acc,
                            const VarianceFloors& floors, AvModel* model) {
  AvUpdateStats stats;
  if (acc.gmm.size() != model->chains.size()) {
    throw std::invalid_argument("UpdateAvModel: statistics of another model");
  }
  const bool coupled = model->Coupled();
  for (size_t c = 0; c < model->chains.size(); ++c) {
    ChainParams& ch = model->chains[c];
    const bool densities =
        opts.update_densities &&
        (opts.density_chains.empty() || std::find(opts.density_chains.begin(),
                                                  opts.density_chains.end(),
                                                  static_cast<int>(c)) != opts.density_chains.end());
    if (densities) {
      for (size_t s = 0; s < ch.streams.size(); ++s) {
        StreamParams& st = ch.streams[s];
        const Eigen::VectorXd* floor = nullptr;
        const Eigen::VectorXd& f = st.feature == Feature::kAudio    ? floors.audio
                                   : st.feature == Feature::kVisual ? floors.visual
                                                                    : floors.joint;
        bool usable = f.size() == model->FeatureDim(st.feature) && (f.array() > 0.0).all();
        if (usable) floor = &f;
        for (size_t k = 0; k < st.gmms.size(); ++k) {
          const AccumDiagGmm& a = acc.gmm[c][s][k];
          if (!(a.TotalOccupancy() > 0.0)) {
            ++stats.classes_kept;
            continue;
          }
          const MleDiagGmmUpdateStats u = MleDiagGmmUpdate(opts.gmm, a, &st.gmms[k], floor);
          stats.floored_variances += u.floored_variances;
          ++stats.classes_updated;
        }
      }
    }
    if (opts.update_transitions) {
      for (Eigen::Index k = 0; k < ch.stay.rows(); ++k) {
        for (Eigen::Index d = 0; d < ch.stay.cols(); ++d) {
          if (FixedByEq19(coupled, static_cast<int>(c), static_cast<int>(d))) continue;
          const double st = acc.stay_count[c](k, d);
          const double ad = acc.advance_count[c](k, d);
          if (opts.transition_prior > 0.0) {
            // Smoothing only where there is evidence: an unseen context keeps its value.
            if (st + ad > 0.0) {
              ch.stay(k, d) = (st + opts.transition_prior) / (st + ad + 2 * opts.transition_prior);
            }
          } else if (st + ad >= opts.min_transition_occupancy) {
            ch.stay(k, d) = st / (st + ad);
          }
        }
      }
    }
  }
  return stats;
}

void SplitAvMixtures(AvModel* model, Feature f, int target_components) {
  for (ChainParams& c : model->chains) {
    for (StreamParams& s : c.streams) {
      if (s.feature != f) continue;
      for (DiagGmm& g : s.gmms) SplitMixtures(&g, target_components);
    }
  }
}

void MergeAvMixtures(AvModel* model, Feature f, double variance_floor) {
  for (ChainParams& c : model->chains) {
    for (StreamParams& s : c.streams) {
      if (s.feature != f) continue;
      for (DiagGmm& g : s.gmms) {
        const Eigen::RowVectorXd mean = g.weights().transpose() * g.means();
        const Eigen::RowVectorXd second =
            g.weights().transpose() * (g.variances() + g.means().cwiseProduct(g.means())).matrix();
        const Eigen::MatrixXd var = (second - mean.cwiseProduct(mean)).cwiseMax(variance_floor);
        g = DiagGmm(Eigen::VectorXd::Ones(1), Eigen::MatrixXd(mean), var);
      }
    }
  }
}

void SplitAvMixtures(AvModel* model, int target_components) {
  for (Feature f : {Feature::kAudio, Feature::kVisual, Feature::kJoint}) {
    SplitAvMixtures(model, f, target_components);
  }
}

AvModel SplitChain(const AvModel& model, int chain) {
  if (model.structure != Structure::kFhmm && model.structure != Structure::kChmm) {
    throw std::invalid_argument("SplitChain: " + model.name + " has one chain");
  }
  if (chain < 0 || chain > 1) throw std::invalid_argument("SplitChain: chain 0 or 1");
  const ChainParams& ch = model.chains[chain];
  AvModel m;
  m.name = model.name + (chain == 0 ? "/audio" : "/visual");
  m.structure = Structure::kHmm;
  m.audio_dim = model.audio_dim;
  m.visual_dim = model.visual_dim;
  ChainParams c = ch;
  c.stay = ch.stay.col(ch.stay.cols() == 3 ? 1 : 0);
  m.chains.push_back(std::move(c));
  return m;
}

void RecombineChain(const AvModel& part, int chain, AvModel* model) {
  if (chain < 0 || chain >= static_cast<int>(model->chains.size()) || part.chains.size() != 1) {
    throw std::invalid_argument("RecombineChain: no such chain");
  }
  ChainParams& ch = model->chains[chain];
  const ChainParams& pc = part.chains[0];
  if (pc.units != ch.units || pc.states_per_unit != ch.states_per_unit ||
      pc.streams.size() != ch.streams.size() || pc.streams[0].feature != ch.streams[0].feature) {
    throw std::invalid_argument("RecombineChain: " + part.name + " does not match chain " +
                                std::to_string(chain) + " of " + model->name);
  }
  ch.streams = pc.streams;
}

}  // namespace chmm
