// The metric catalogue: complete, consistent, and the source of MetricNames and HigherIsBetter.
#include "metric_catalogue.h"

#include <set>
#include <string>

#include <gtest/gtest.h>

namespace jointlab::server {
namespace {

bool Has(const std::string& s, const char* part) {
  return s.find(part) != std::string::npos;
}

TEST(MetricCatalogueTest, EveryEntryIsCompleteAndNamedOnce) {
  std::set<std::string> names;
  const std::set<std::string> units = {"deg", "mm", "%", "1", "count", "flag", ""};
  for (const MetricInfo& m : MetricCatalogue()) {
    EXPECT_TRUE(names.insert(m.name).second) << m.name << " twice";
    EXPECT_FALSE(m.definition.empty()) << m.name;
    EXPECT_FALSE(m.types.empty()) << m.name;
    EXPECT_TRUE(units.count(m.unit)) << m.name << ": unit " << m.unit;
    // The unit is in the name where the name carries one.
    if (Has(m.name, "_deg")) {
      EXPECT_EQ(m.unit, "deg") << m.name;
    }
    if (Has(m.name, "_mm")) {
      EXPECT_EQ(m.unit, "mm") << m.name;
    }
    // Errors improve downwards; accuracy, fit and improvement (of an RMS too) upwards.
    const bool up =
        Has(m.name, "accuracy") || Has(m.name, "fit_percent") || Has(m.name, "improvement");
    if (up) {
      EXPECT_EQ(m.better, Better::kHigher) << m.name;
    } else if (Has(m.name, "error") || Has(m.name, "rmse") || Has(m.name, "gap")) {
      EXPECT_EQ(m.better, Better::kLower) << m.name;
    }
    EXPECT_EQ(HigherIsBetter(m.name), m.better == Better::kHigher) << m.name;
    EXPECT_EQ(FindMetric(m.name), &m);
  }
  EXPECT_EQ(FindMetric("no_such_metric"), nullptr);
  EXPECT_FALSE(HigherIsBetter("no_such_metric"));
}

TEST(MetricCatalogueTest, MetricNamesOfEachJobTypeComeFromIt) {
  // The counts each job type reported before the catalogue existed; train_controller has since
  // gained the pass-through figures and the _mm names of a linear axis (4 -> 10), experiments
  // the linear model beside the RKNN and the hold-out RMS of both (35 -> 42), then the grey-box
  // model's four figures, which model was used, the saturated share and the controller attempts
  // (42 -> 49; simulate 3), then how the error on u = r changes from one period to the next
  // (49 -> 51), then how much the model amplifies a small input difference (51 -> 52).
  EXPECT_EQ(MetricNames(JobType::kSimulate).size(), 3u);
  EXPECT_EQ(MetricNames(JobType::kIdentify).size(), 50u);
  EXPECT_EQ(MetricNames(JobType::kTrainController).size(), 10u);
  EXPECT_EQ(MetricNames(JobType::kExperiment).size(), 52u);
  for (const std::string& n : MetricNames(JobType::kExperiment)) {
    ASSERT_NE(FindMetric(n), nullptr) << n;
    EXPECT_FALSE(Has(n, "_mm")) << n;  // experiments run on the simulated joint, in degrees
  }
}

}  // namespace
}  // namespace jointlab::server
