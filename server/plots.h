// The standard plots of a job, described for the renderer: tracking, error, identification,
// objective, as far as the job type has them.
#pragma once

#include <string>
#include <vector>

#include "jointlab/render/plot.h"
#include "spec.h"
#include "spec_runner.h"

namespace jointlab::server {

/// One standard plot: its name in URLs ("tracking"), its title, and its description.
struct StandardPlot {
  std::string name;
  std::string title;
  render::PlotSpec spec;
};

/// The standard plots of a finished job at the given size (pixels, 64..4096).
std::vector<StandardPlot> StandardPlots(const JobSpec& spec, const JobOutput& out, int width = 1200,
                                        int height = 600);

/// Names of the standard plots a job of this type can have.
std::vector<std::string> StandardPlotNames(JobType type);

}  // namespace jointlab::server
