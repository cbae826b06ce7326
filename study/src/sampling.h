// Sampling helpers shared by the random and the Bayesian methods (private to the study room).
#pragma once

#include <random>

#include <nlohmann/json.hpp>

#include "jointlab/study/study.h"

namespace jointlab::study::detail {

/// One draw of a parameter's value.
nlohmann::json Draw(const Domain& d, std::mt19937_64& rng);
/// The number of configurations when every parameter has finitely many values, else 0.
double FiniteSize(const StudySpec& spec);
/// A number as JSON: an integer when it is one, else a double.
nlohmann::json Number(double v, bool integer);
/// Every value a finite parameter takes (GridValues, and every integer of kInt).
std::vector<nlohmann::json> AllValues(const Domain& d);

}  // namespace jointlab::study::detail
