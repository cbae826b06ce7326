classdef JointlabClient < handle
  % JointlabClient  The jointlab REST API from MATLAB or GNU Octave (7 or newer).
  %
  %   c = JointlabClient()                       % $JOINTLAB_URL or http://127.0.0.1:8080
  %   c = JointlabClient(url, 'Token', tok, 'Timeout', 60)
  %   ds  = c.uploadDataset(t, u, y, 'Name', 'axis 2', 'Unit', 'deg');  % column vectors
  %   ds  = c.uploadFile('DATA_EMPS.mat', 'T', 't', 'U', 'qg', 'Y', 'qm', 'Unit', 'm');
  %   v   = c.matVariables('DATA_EMPS.mat');     % v(k).path, v(k).class, v(k).shape
  %   job = c.submit(struct('type', 'identify', 'data', c.ref(ds)));
  %   job = c.wait(job.id, 'Verbose', true);     % errors with the job's reason if it failed
  %   m   = c.metrics(job.id);                   % struct: m.rknn_rmse_mm ...
  %   tr  = c.trajectory(job.id, 'identification');   % struct of column vectors, tr.dt
  %   cmp = c.compare({id1, id2}, {'tracking_settled_max_error_deg'});
  %
  % Ids are char rows; jobs, datasets and metrics come back as structs decoded from the
  % server's JSON (jsondecode). Units: t in seconds; angles in the dataset's unit for measured
  % records, rad for a plant run; figures carry their unit in their name (_deg, _mm).
  %
  % Errors: identifier 'jointlab:api' with the server's status, code, message and field
  % ("POST /api/v1/datasets: 400 invalid_dataset: ... (field y)"), 'jointlab:jobFailed' for a
  % job that failed or was cancelled, 'jointlab:transport' when the server cannot be reached.
  %
  % Transport: MATLAB's webread/webwrite. GNU Octave's webwrite sends form fields only (it
  % splits its data at '=' and '&'), which jointlab refuses on purpose (a form is what another
  % site can post without asking), so under Octave every request goes through curl instead.

  properties (SetAccess = private)
    Url      % server root, e.g. 'http://127.0.0.1:8080' (no trailing slash)
    Token    % bearer token ('' = none)
    Timeout  % seconds for one request
  end

  methods
    function obj = JointlabClient(url, varargin)
      if nargin < 1 || isempty(url)
        url = getenv('JOINTLAB_URL');
        if isempty(url), url = 'http://127.0.0.1:8080'; end
      end
      o = JointlabClient.options(varargin, struct('Token', getenv('JOINTLAB_TOKEN'), 'Timeout', 60));
      while ~isempty(url) && url(end) == '/', url(end) = []; end
      obj.Url = url;
      obj.Token = strtrim(o.Token);
      obj.Timeout = o.Timeout;
    end

    function h = health(obj)
      % The server's /healthz document.
      h = obj.json('GET', '/healthz');
    end

    function ds = uploadDataset(obj, t, u, y, varargin)
      % A dataset from column vectors u and y (and t, s; [] with 'Dt' for a uniform step).
      % Options: 'Name', 'Unit' ('rad', 'deg', 'm', 'mm'; default 'rad'), 'Dt' (s).
      o = JointlabClient.options(varargin, struct('Name', '', 'Unit', 'rad', 'Dt', []));
      u = u(:); y = y(:);
      if numel(u) ~= numel(y)
        error('jointlab:usage', 'uploadDataset: u has %d samples and y %d', numel(u), numel(y));
      end
      if isempty(t)
        if isempty(o.Dt), error('jointlab:usage', 'uploadDataset: give t or ''Dt'''); end
        t = (0:numel(u) - 1)' * o.Dt;
      end
      t = t(:);
      if numel(t) ~= numel(u)
        error('jointlab:usage', 'uploadDataset: t has %d samples and u %d', numel(t), numel(u));
      end
      csv = ['t,u,y' char(10) sprintf('%.17g,%.17g,%.17g\n', [t u y]')];
      q = struct('name', o.Name, 'unit', o.Unit);
      ds = jsondecode(obj.request('POST', ['/api/v1/datasets' JointlabClient.query(q)], ...
                                  csv, 'text/csv'));
    end

    function ds = uploadFile(obj, path, varargin)
      % A dataset from a file: CSV (header t,u,y), JSON, or a MAT file (by its extension, or
      % 'Format'). For a MAT file name the variables: 'T', 'U', 'Y' (struct paths and rows
      % such as 'rec.act_pos_deg[2,:]' work), or 'Dt' instead of 'T'; per-signal units with
      % 'UUnit', 'YUnit'. 'Name' (default: the file's name), 'Unit' (default 'rad').
      [~, base, ext] = fileparts(path);
      o = JointlabClient.options(varargin, struct('Name', [base ext], 'Unit', 'rad', ...
          'Format', lower(strrep(ext, '.', '')), 'T', '', 'U', '', 'Y', '', 'Dt', [], ...
          'UUnit', '', 'YUnit', ''));
      q = struct('name', o.Name, 'unit', o.Unit);
      switch o.Format
        case 'mat'
          q.format = 'mat';
          for f = {'T', 'U', 'Y', 'UUnit', 'YUnit'}
            key = lower(strrep(f{1}, 'Unit', '_unit'));
            if ~isempty(o.(f{1})), q.(key) = o.(f{1}); end
          end
          if ~isempty(o.Dt), q.dt = sprintf('%.17g', o.Dt); end
          type = 'application/x-matlab-data';
        case 'json'
          type = 'application/json';
        otherwise
          type = 'text/csv';
      end
      fid = fopen(path, 'r');
      if fid < 0, error('jointlab:usage', 'uploadFile: cannot open %s', path); end
      bytes = fread(fid, Inf, '*uint8')';
      fclose(fid);
      ds = jsondecode(obj.request('POST', ['/api/v1/datasets' JointlabClient.query(q)], ...
                                  bytes, type));
    end

    function v = matVariables(obj, path)
      % The variables of a MAT file, to pick 'T', 'U', 'Y' from (nothing is stored): a struct
      % array with fields path, class, shape (rows first) and numeric (a signal can be read
      % from it), every top-level variable and the fields of 1x1 structs, in the file's order.
      fid = fopen(path, 'r');
      if fid < 0, error('jointlab:usage', 'matVariables: cannot open %s', path); end
      bytes = fread(fid, Inf, '*uint8')';
      fclose(fid);
      doc = jsondecode(obj.request('POST', '/api/v1/datasets/mat-variables', bytes, ...
                                   'application/x-matlab-data'));
      v = doc.variables;
    end

    function r = ref(~, ds)
      % The spec's reference to a stored dataset: struct('kind', 'dataset', 'id', ds.id).
      if isstruct(ds), ds = ds.id; end
      r = struct('kind', 'dataset', 'id', ds);
    end

    function job = submit(obj, spec)
      % Submits a spec (a struct, JSON text, or the path of a .json file); returns the queued
      % job's document.
      if isstruct(spec)
        text = jsonencode(spec);
      elseif ischar(spec) && exist(spec, 'file') == 2
        text = fileread(spec);
      else
        text = spec;
      end
      job = jsondecode(obj.request('POST', '/api/v1/jobs', text, 'application/json'));
    end

    function job = getJob(obj, id)
      % A job's document (spec, status, progress, metrics, models, trajectories).
      job = obj.json('GET', ['/api/v1/jobs/' JointlabClient.esc(id)]);
    end

    function job = wait(obj, id, varargin)
      % Waits until the job has finished; errors ('jointlab:jobFailed') unless it succeeded.
      % Options: 'Timeout' (s, default Inf), 'Verbose' (print progress), 'Poll' (s, 0.25).
      o = JointlabClient.options(varargin, struct('Timeout', Inf, 'Verbose', false, 'Poll', 0.25));
      if isstruct(id), id = id.id; end
      t0 = tic;
      said = '';
      while true
        job = obj.getJob(id);
        if o.Verbose
          line = JointlabClient.progressLine(job);
          if ~strcmp(line, said), fprintf('%s\n', line); said = line; end
        end
        if any(strcmp(job.status, {'succeeded', 'failed', 'cancelled'})), break; end
        if toc(t0) > o.Timeout
          error('jointlab:timeout', 'job %s is still %s after %g s', id, job.status, o.Timeout);
        end
        pause(o.Poll);
      end
      if ~strcmp(job.status, 'succeeded')
        why = '';
        if isfield(job, 'error') && isstruct(job.error) && isfield(job.error, 'message')
          why = [': ' job.error.message];
        end
        error('jointlab:jobFailed', 'job %s %s%s', id, job.status, why);
      end
    end

    function job = cancel(obj, id)
      % Asks the server to cancel a job; returns its document.
      job = jsondecode(obj.request('POST', ['/api/v1/jobs/' JointlabClient.esc(id) '/cancel'], ...
                                   '', 'application/json'));
    end

    function d = deleteJob(obj, id, varargin)
      % Deletes a job; 'Cascade' true also deletes what refers to it, 'DryRun' only says what.
      o = JointlabClient.options(varargin, struct('Cascade', false, 'DryRun', false));
      q = struct('cascade', JointlabClient.bool(o.Cascade), 'dry_run', JointlabClient.bool(o.DryRun));
      d = jsondecode(obj.request('DELETE', ['/api/v1/jobs/' JointlabClient.esc(id) ...
                                            JointlabClient.query(q)], '', ''));
    end

    function m = metrics(obj, id)
      % A job's figures as a struct (field names are the metric names of the catalogue).
      job = obj.getJob(id);
      m = struct();
      if isfield(job, 'metrics') && isstruct(job.metrics), m = job.metrics; end
    end

    function tr = trajectory(obj, id, name)
      % A trajectory ('run', 'identification', 'controller_training', ...) as a struct of
      % column vectors named by the server's columns (t in s), with its step in tr.dt (s).
      if nargin < 3, name = 'run'; end
      text = obj.request('GET', ['/api/v1/jobs/' JointlabClient.esc(id) '/trajectories/' ...
                                 JointlabClient.esc(name) '?format=csv'], '', '');
      nl = find(text == char(10), 1);
      head = strsplit(strtrim(text(1:nl - 1)), ',');
      v = sscanf(strrep(text(nl + 1:end), ',', ' '), '%f');
      v = reshape(v, numel(head), [])';
      tr = struct();
      for k = 1:numel(head), tr.(matlab.lang.makeValidName(head{k})) = v(:, k); end
      tr.dt = NaN;
      if size(v, 1) > 1 && isfield(tr, 't'), tr.dt = tr.t(2) - tr.t(1); end
    end

    function c = compare(obj, ids, names)
      % The figures `names` (cellstr; default: every metric the first job has) of the jobs
      % `ids` side by side: c.values(i, j) is metric i of job j (NaN where a job has none).
      if ischar(ids), ids = {ids}; end
      jobs = cellfun(@(id) obj.getJob(id), ids, 'UniformOutput', false);
      if nargin < 3 || isempty(names)
        names = {};
        if isfield(jobs{1}, 'metrics') && isstruct(jobs{1}.metrics)
          names = fieldnames(jobs{1}.metrics)';
        end
      end
      c = struct('ids', {ids}, 'names', {names}, 'values', NaN(numel(names), numel(ids)));
      for j = 1:numel(jobs)
        for i = 1:numel(names)
          if isfield(jobs{j}, 'metrics') && isfield(jobs{j}.metrics, names{i})
            c.values(i, j) = jobs{j}.metrics.(names{i});
          end
        end
      end
    end

    function doc = json(obj, method, path)
      % GET (or any body-less request) of a JSON document, decoded.
      doc = jsondecode(obj.request(method, path, '', ''));
    end

    function text = request(obj, method, path, body, type)
      % One request; returns the answer's body as text, or errors with the server's reason.
      url = [obj.Url path];
      if exist('OCTAVE_VERSION', 'builtin')
        [status, text] = obj.curl(method, url, body, type);
      else
        [status, text] = obj.web(method, url, body, type);
      end
      if status < 200 || status >= 300
        JointlabClient.raise(method, path, status, text);
      end
    end
  end

  methods (Access = private)
    function [status, text] = curl(obj, method, url, body, type)
      out = [tempname() '.out'];
      args = {'-sS', '-X', method, '-o', out, '-w', '%{http_code}', ...
              '--max-time', sprintf('%g', obj.Timeout)};
      if ~isempty(obj.Token), args = [args, {'-H', ['Authorization: Bearer ' obj.Token]}]; end
      in = '';
      if ~isempty(body) || strcmp(method, 'POST')
        in = [tempname() '.in'];
        fid = fopen(in, 'w');
        fwrite(fid, body, class(body));
        fclose(fid);
        if isempty(type), type = 'application/json'; end
        args = [args, {'-H', ['Content-Type: ' type], '--data-binary', ['@' in]}];
      end
      cmd = ['curl ' JointlabClient.shell(args{:}) ' ' JointlabClient.shell(url) ' 2>&1'];
      [rc, said] = system(cmd);
      said = strtrim(said);
      code = said(max(1, end - 2):end);  % -w prints the status last, after any complaint
      if ~isempty(in), delete(in); end
      text = '';
      if exist(out, 'file') == 2
        text = fileread(out);
        delete(out);
      end
      status = str2double(code);
      if rc ~= 0 || isnan(status) || status == 0
        error('jointlab:transport', '%s %s: cannot reach the server (%s)', method, url, ...
              strtrim(said(1:max(0, end - 3))));
      end
    end

    function [status, text] = web(obj, method, url, body, type)
      hdr = cell(0, 2);
      if ~isempty(obj.Token), hdr = {'Authorization', ['Bearer ' obj.Token]}; end
      opts = weboptions('RequestMethod', lower(method), 'ContentType', 'text', ...
                        'Timeout', obj.Timeout, 'HeaderFields', hdr);
      try
        if strcmp(method, 'GET') || strcmp(method, 'DELETE')
          text = webread(url, opts);
        else
          if isempty(type), type = 'application/json'; end
          opts.MediaType = type;
          text = webwrite(url, body, opts);
        end
        status = 200;
      catch err
        tok = regexp(err.message, 'Status (\d{3})', 'tokens', 'once');
        if isempty(tok), error('jointlab:transport', '%s %s: %s', method, url, err.message); end
        status = str2double(tok{1});
        text = err.message;
      end
      if ~ischar(text), text = char(text(:)'); end
    end
  end

  methods (Static, Access = private)
    function o = options(args, o)
      % Name-value pairs over the defaults in struct o; an unknown name is an error naming it.
      if mod(numel(args), 2) ~= 0, error('jointlab:usage', 'options come in name-value pairs'); end
      for k = 1:2:numel(args)
        name = args{k};
        f = fieldnames(o);
        hit = f(strcmpi(f, name));
        if isempty(hit)
          error('jointlab:usage', 'unknown option ''%s'' (known: %s)', name, strjoin(f', ', '));
        end
        o.(hit{1}) = args{k + 1};
      end
    end

    function s = query(q)
      % '?a=1&b=x' of the non-empty fields of q, each percent-encoded.
      f = fieldnames(q);
      parts = {};
      for k = 1:numel(f)
        v = q.(f{k});
        if isempty(v), continue; end
        parts{end + 1} = [f{k} '=' JointlabClient.esc(v)]; %#ok<AGROW>
      end
      s = '';
      if ~isempty(parts), s = ['?' strjoin(parts, '&')]; end
    end

    function s = esc(v)
      % Percent-encoding of a path segment or a query value (RFC 3986 unreserved kept).
      v = char(v);
      s = '';
      for ch = v
        if any(ch == ['A':'Z' 'a':'z' '0':'9' '-_.~'])
          s(end + 1) = ch; %#ok<AGROW>
        else
          s = [s sprintf('%%%02X', double(ch))]; %#ok<AGROW>
        end
      end
    end

    function s = bool(b)
      if b, s = 'true'; else, s = 'false'; end
    end

    function s = shell(varargin)
      % Each argument single-quoted for /bin/sh.
      q = cellfun(@(a) ['''' strrep(a, '''', '''\''''') ''''], varargin, 'UniformOutput', false);
      s = strjoin(q, ' ');
    end

    function line = progressLine(job)
      line = job.status;
      if isfield(job, 'progress') && isstruct(job.progress)
        p = job.progress;
        if isfield(p, 'phase'), line = [line ' ' p.phase]; end
        if isfield(p, 'fraction') && isnumeric(p.fraction) && ~isempty(p.fraction)
          line = sprintf('%s %3.0f %%', line, 100 * p.fraction);
        end
      end
    end

    function raise(method, path, status, text)
      msg = strtrim(text);
      code = '';
      field = '';
      try
        e = jsondecode(text);
        if isfield(e, 'error'), e = e.error; end
        if isfield(e, 'message'), msg = e.message; end
        if isfield(e, 'code'), code = [e.code ': ']; end
        if isfield(e, 'field') && ischar(e.field) && ~isempty(e.field)
          field = [' (field ' e.field ')'];
        end
      catch
      end
      error('jointlab:api', '%s %s: %d %s%s%s', method, path, status, code, msg, field);
    end
  end
end
