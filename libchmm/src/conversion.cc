// EM-based A/V conversion (see conversion.h).
#include "chmm/conversion.h"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>

#include "chmm/inference.h"
#include "chmm/training.h"

namespace chmm {

namespace {

constexpr double kNegInf = -std::numeric_limits<double>::infinity();

// Where the visual stream is: chain, stream, and the first of its columns in that stream's
// feature (audio_dim for the joint HMM, else 0).
struct VisualStream {
  int chain = -1;
  int stream = -1;
  int offset = 0;
};

VisualStream FindVisualStream(const AvModel& m) {
  VisualStream v;
  switch (m.structure) {
    case Structure::kHmm: {
      const Feature f = m.chains[0].streams[0].feature;
      if (f == Feature::kAudio) {
        throw std::invalid_argument(m.name + ": an audio-only model has no visual parameters");
      }
      v = {0, 0, f == Feature::kJoint ? m.audio_dim : 0};
      break;
    }
    case Structure::kMshmm:
      v = {0, 1, 0};
      break;
    case Structure::kFhmm:
    case Structure::kChmm:
      v = {1, 0, 0};
      break;
  }
  return v;
}

// Forward-backward of the whole model; the visual chain's state posteriors into *gamma.
double Posteriors(const AvModel& m, const UtteranceLattice& lat, int visual_chain,
                  Eigen::MatrixXd* gamma) {
  if (m.Coupled()) {
    CoupledPosteriors p = CoupledForwardBackward(lat.loglik[0], lat.loglik[1], lat.coupled);
    if (!p.ok) return kNegInf;
    *gamma = std::move(p.gamma_v);
    return p.log_likelihood;
  }
  double total = 0.0;
  for (size_t c = 0; c < lat.loglik.size(); ++c) {
    ChainPosteriors p = ForwardBackward(lat.loglik[c], lat.chain_trans[c]);
    if (!p.ok) return kNegInf;
    total += p.log_likelihood;
    if (static_cast<int>(c) == visual_chain) *gamma = std::move(p.gamma);
  }
  return total;
}

double Rms(const Eigen::MatrixXf& x) {
  return x.size() == 0 ? 0.0 : std::sqrt(x.cast<double>().squaredNorm() / x.size());
}

}  // namespace

std::string ConversionOptions::Validate() const {
  if (max_iterations < 0) return "max_iterations must be >= 0";
  if (!(tolerance >= 0.0) || !std::isfinite(tolerance)) return "tolerance must be >= 0";
  return "";
}

Eigen::MatrixXf MixtureCentres(const AvModel& model, const AvUtterance& utt,
                               const std::vector<int>& positions) {
  const VisualStream vs = FindVisualStream(model);
  const ChainParams& ch = model.chains[vs.chain];
  const std::vector<int> classes = PositionClasses(ch, utt.phonemes);
  const int num_positions = static_cast<int>(classes.size());
  Eigen::MatrixXf out(static_cast<Eigen::Index>(positions.size()), model.visual_dim);
  for (size_t t = 0; t < positions.size(); ++t) {
    if (positions[t] < 0 || positions[t] >= num_positions) {
      throw std::invalid_argument(utt.id + ": position " + std::to_string(positions[t]) +
                                  " outside the utterance model");
    }
    const DiagGmm& g = ch.streams[vs.stream].gmms[classes[positions[t]]];
    const Eigen::RowVectorXd centre = g.weights().transpose() * g.means();
    out.row(static_cast<Eigen::Index>(t)) =
        centre.segment(vs.offset, model.visual_dim).cast<float>();
  }
  return out;
}

std::vector<int> AudioViterbiPositions(const AvModel& model, const AvUtterance& utt) {
  FindVisualStream(model);  // refuses audio-only models
  const int frames = static_cast<int>(utt.audio.rows());
  if (frames < 1 || utt.audio.cols() != model.audio_dim || utt.phonemes.empty()) {
    throw std::invalid_argument(utt.id + ": no audio features of the model's dimension");
  }
  // The lattice with uninformative visual features gives the classes and the transitions; the
  // audio log-likelihood of each position of the audio chain (chain 0) is computed here, from the
  // audio dimensions alone for a joint stream.
  AvUtterance u = utt;
  u.visual = Eigen::MatrixXf::Zero(frames, model.visual_dim);
  const UtteranceLattice lat = BuildLattice(model, u);
  const std::vector<int>& classes = lat.classes[0];
  const int positions = static_cast<int>(classes.size());
  const StreamParams& st = model.chains[0].streams[0];
  std::map<int, Eigen::VectorXd> by_class;
  Eigen::MatrixXd ll(frames, positions);
  for (int p = 0; p < positions; ++p) {
    const int k = classes[p];
    auto it = by_class.find(k);
    if (it == by_class.end()) {
      const DiagGmm& g = st.gmms[k];
      DiagGmm audio_part = g;
      if (st.feature == Feature::kJoint) {  // the marginal of the audio dimensions
        audio_part = DiagGmm(g.weights(), g.means().leftCols(model.audio_dim),
                             g.variances().leftCols(model.audio_dim));
      }
      it = by_class.emplace(k, audio_part.LogLikelihoods(utt.audio)).first;
    }
    ll.col(p) = it->second;
  }
  if (model.Coupled()) {
    const CoupledPath path =
        CoupledViterbi(ll, Eigen::MatrixXd::Zero(frames, positions), lat.coupled);
    return path.ok ? path.visual_states : std::vector<int>();
  }
  const ChainPath path = Viterbi(ll, lat.chain_trans[0]);
  return path.ok ? path.states : std::vector<int>();
}

ConversionResult ConvertEm(const AvModel& model, const AvUtterance& utt,
                           const Eigen::MatrixXf& initial, const ConversionOptions& opts) {
  const std::string why = opts.Validate();
  if (!why.empty()) throw std::invalid_argument("ConvertEm: " + why);
  const VisualStream vs = FindVisualStream(model);
  if (initial.cols() != model.visual_dim || initial.rows() != utt.audio.rows()) {
    throw std::invalid_argument(
        utt.id + ": initial visual parameters are " + std::to_string(initial.rows()) + " x " +
        std::to_string(initial.cols()) + ", want " + std::to_string(utt.audio.rows()) + " x " +
        std::to_string(model.visual_dim));
  }
  AvUtterance u;
  u.id = utt.id;
  u.audio = utt.audio;
  u.phonemes = utt.phonemes;
  u.visual = initial;
  const int frames = u.NumFrames();
  const int dv = model.visual_dim;
  ConversionResult res;

  // One E step: the objective of u.visual, and (when wanted) the M step's estimate; without one,
  // the viseme posteriors.
  auto step = [&](Eigen::MatrixXf* next) -> double {
    const UtteranceLattice lat = BuildLattice(model, u);
    Eigen::MatrixXd gamma;
    const double ll = Posteriors(model, lat, vs.chain, &gamma);
    if (ll == kNegInf) {
      throw std::invalid_argument(utt.id + ": no path through the utterance model (" +
                                  std::to_string(frames) + " frames)");
    }
    if (next == nullptr) {
      const ChainParams& ch = model.chains[vs.chain];
      res.viseme_posteriors = Eigen::MatrixXf::Zero(frames, NumVisemes());
      for (size_t p = 0; p < lat.classes[vs.chain].size(); ++p) {
        const int unit = lat.classes[vs.chain][p] / ch.states_per_unit;
        const int v = ch.units == UnitSet::kViseme ? unit : VisemeOf(unit);
        res.viseme_posteriors.col(v) += gamma.col(static_cast<Eigen::Index>(p)).cast<float>();
      }
      return ll;
    }
    Eigen::MatrixXd num = Eigen::MatrixXd::Zero(frames, dv);
    Eigen::MatrixXd den = Eigen::MatrixXd::Zero(frames, dv);
    const std::vector<int>& classes = lat.classes[vs.chain];
    for (const UtteranceLattice::StreamTerms& terms : lat.terms) {
      if (terms.chain != vs.chain || terms.stream != vs.stream) continue;
      for (size_t i = 0; i < terms.distinct.size(); ++i) {
        Eigen::VectorXd occ = Eigen::VectorXd::Zero(frames);
        for (size_t p = 0; p < classes.size(); ++p) {
          if (classes[p] == terms.distinct[i]) occ += gamma.col(static_cast<Eigen::Index>(p));
        }
        if (!(occ.maxCoeff() > 0.0)) continue;
        const DiagGmm& g = model.chains[vs.chain].streams[vs.stream].gmms[terms.distinct[i]];
        // γ_t(q, k) = occupation x component share (A.15); or the variants of ConversionOptions.
        Eigen::MatrixXd r = terms.comp[i];
        const Eigen::RowVectorXd w = g.weights().transpose();
        for (Eigen::Index t = 0; t < frames; ++t) {
          if (!(occ[t] > 0.0)) {
            r.row(t).setZero();
          } else if (opts.weighting == ComponentWeighting::kPrior) {
            r.row(t) = w * occ[t];
          } else {
            r.row(t) = ((r.row(t).array() - terms.total[i][t]).exp() * occ[t]).matrix();
            if (opts.weighting == ComponentWeighting::kPrinted) r.row(t).array() *= w.array();
          }
        }
        num.noalias() += r * g.means_invvars().middleCols(vs.offset, dv);
        den.noalias() += r * g.inv_vars().middleCols(vs.offset, dv);
      }
    }
    *next = num.cwiseQuotient(den).cast<float>();
    return ll;
  };

  for (int l = 1; l <= opts.max_iterations; ++l) {
    Eigen::MatrixXf next;
    res.objective.push_back(step(&next) / frames);
    const double change = Rms(next - u.visual);
    res.change.push_back(change);
    u.visual = std::move(next);
    res.iterations = l;
    if (change <= opts.tolerance * Rms(u.visual)) {
      res.converged = true;
      break;
    }
  }
  res.objective.push_back(step(nullptr) / frames);
  // EM's guarantee, checked by the same monitor as training's (it throws on a fall). The other
  // weightings are not EM and have no such guarantee.
  if (opts.weighting == ComponentWeighting::kPosterior) {
    ConvergenceMonitor monitor(utt.id + ": A/V conversion", 0.0,
                               static_cast<int>(res.objective.size()));
    for (double objective : res.objective) monitor.Report(objective);
  }
  res.visual = std::move(u.visual);
  return res;
}

}  // namespace chmm
