// The lanes of GuardedServer's request threads, apart from it so that the API can name them
// without the HTTP library's header.
#pragma once

#include <functional>
#include <string_view>

namespace jointlab::api {

/// Which threads serve a request (see http_server.h).
enum class RequestLane {
  kGeneral,  ///< any request thread
  kStream,   ///< a long-lived streamed answer: a stream thread, or a request thread when none is
             ///< idle
  kProbe,    ///< a quick health or metrics probe: a request thread or a reserve thread
};

/// Chooses a request's lane from its method and path (no query); called on the poll thread.
using LaneClassifier = std::function<RequestLane(std::string_view method, std::string_view path)>;

}  // namespace jointlab::api
