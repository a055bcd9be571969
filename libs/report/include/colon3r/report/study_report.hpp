// The files of a seed study (pipeline/study.hpp) for a person to look at:
//   dir/study.json        pipeline::StudyToJson
//   dir/table1.md         Table I: Theta_0, source-only and Colon3R on every held-out set,
//                         mean +- ci95 over seeds
//   dir/table2.md         Table II: every mode on every set, mean +- ci95, the paired difference
//                         against source-only with its bootstrap interval, seeds better
//   dir/study.html        both tables, the selection record and the plots (self-contained page,
//                         pictures by relative path)
//   dir/plots/<set>_<metric>.png  per arm: each seed's value (dots), mean and ci95 (bar)
//   dir/plots/gate_seed<S>.png    S_k and Delta_scale of Colon3R's run against tau_sup /
//                         tau_scale, the hold period shaded, accepted (green) / rejected (red)
// Every file written atomically. IoError naming the path when one cannot be written.
#pragma once

#include <string>

#include "colon3r/core/status.hpp"
#include "colon3r/pipeline/study.hpp"

namespace colon3r::report {

// The Markdown of table1.md and table2.md.
std::string StudyTableOne(const pipeline::StudySummary& summary);
std::string StudyTableTwo(const pipeline::StudySummary& summary);

Status WriteStudyReport(const pipeline::StudySummary& summary, const std::string& dir);

}  // namespace colon3r::report
